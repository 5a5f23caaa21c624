"""A bake's slider and drivers: the custom property that drives its keys, the simple
expressions (a hat per key) that Blender evaluates without Python, and holding a full
bake at the source while its preview exists."""

import bpy

from .actions import action_is_empty, anim_data_is_empty, fcurve_collection, find_fcurve
from .records import record, slider_path

#: Name of the slider variable in the drivers' expressions.
VARIABLE = "t"


def driver_expression(i, count):
    """Simple expression of the slider ``t`` giving the weight of key ``i`` of ``count``.

    A hat of width ``1 / (count - 1)`` around ``t = i / (count - 1)``; the first
    and last keys stay at 1 beyond the ends. Only min, max, abs and arithmetic:
    Blender's simple-expression evaluator runs it without Python.
    """
    m = count - 1
    t = VARIABLE
    if i == 0:
        return f"min(1, max(0, 1 - {t}*{m}))"
    if i == m:
        return f"min(1, max(0, {t}*{m} - {m - 1}))"
    return f"max(0, 1 - abs({t}*{m} - {i}))"


def hat_expression(i, values):
    """Simple expression of the slider ``t`` giving the weight of key ``i`` when the baked
    frames sit at the slider values ``values`` (increasing; a morph through several keys,
    whose frames are evenly spaced between consecutive keys but not over the whole slider).
    A hat that is 1 at ``values[i]`` and 0 at its neighbours; the ends hold at 1 beyond."""
    m = len(values) - 1
    t = VARIABLE
    v = [repr(float(x)) for x in values]
    if i == 0:
        return f"min(1, max(0, ({v[1]} - {t})/({v[1]} - {v[0]})))"
    if i == m:
        return f"min(1, max(0, ({t} - {v[m - 1]})/({v[m]} - {v[m - 1]})))"
    return (f"max(0, min(({t} - {v[i - 1]})/({v[i]} - {v[i - 1]}), "
            f"({v[i + 1]} - {t})/({v[i + 1]} - {v[i]})))")


def add_driver(kb, obj, name, i, count, expression=None):
    """Drive ``kb.value`` by bake ``name``'s slider on ``obj`` (key ``i`` of ``count``, or the
    given ``expression``)."""
    fc = kb.driver_add("value")
    driver = fc.driver
    driver.type = 'SCRIPTED'
    while driver.variables:
        driver.variables.remove(driver.variables[0])
    var = driver.variables.new()
    var.name = VARIABLE
    var.type = 'SINGLE_PROP'
    target = var.targets[0]
    target.id_type = 'OBJECT'
    target.id = obj
    target.data_path = slider_path(name)
    driver.expression = expression or driver_expression(i, count)
    return fc


def remove_slider(obj, name, owns_action):
    """Remove bake ``name``'s slider F-curve and property; the action too if it is left empty
    and the bakes made it. Returns whether another bake must now own the action."""
    fcurves = fcurve_collection(obj)
    if fcurves is not None:
        fc = fcurves.find(slider_path(name))
        if fc is not None:
            fcurves.remove(fc)
    if name in obj.keys():
        del obj[name]
    ad = obj.animation_data
    if not owns_action or ad is None or ad.action is None:
        return False
    action = ad.action
    if not action_is_empty(action):
        return True
    ad.action = None
    if action.users == 0:
        bpy.data.actions.remove(action)
    if anim_data_is_empty(ad):
        obj.animation_data_clear()
    return False


def full_name(rec):
    """The name of the full bake a preview record stands in for, or None for a full bake."""
    from .inputs import PREVIEW_SUFFIX

    if rec is None or not rec.preview or not rec.name.endswith(PREVIEW_SUFFIX):
        return None
    return rec.name[:-len(PREVIEW_SUFFIX)]


def hold(obj, name, hold):
    """While its preview exists, bake ``name`` rests at the source: its slider's F-curve is
    muted and the slider 0 (the two would add up otherwise); released, it plays again."""
    rec = record(obj, name)
    if rec is None or rec.preview:
        return
    fc = find_fcurve(obj, slider_path(name))
    if fc is not None:
        fc.mute = hold
    if hold and name in obj.keys():
        obj[name] = 0.0
