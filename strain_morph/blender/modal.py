"""What running modal operators have set up, so it can be undone even without them.

Blender frees the modal handlers of an add-on that is disabled without calling
their ``cancel()``: the timers, the status-bar text, the header text and the
modal cursor they set would stay behind. Every modal operator here records what
it sets in :data:`_live` and removes its entry when it ends; :func:`clear_all`
(called from ``unregister``) undoes whatever is left.

Windows and areas are remembered by pointer and looked up again before use, so a
closed window or area is skipped instead of touched.
"""

import bpy

_live = {}


class Entry:
    """What one running modal operator has set up."""

    def __init__(self, window):
        self.window = window.as_pointer() if window is not None else None
        self.timer = None
        self.status = False
        self.header_area = None
        self.cursor = False


def begin(op, window):
    """Start recording for operator instance ``op`` running in ``window``."""
    entry = Entry(window)
    _live[id(op)] = entry
    return entry


def entry_of(op):
    return _live.get(id(op))


def _window(pointer):
    wm = bpy.context.window_manager
    return next((w for w in wm.windows if w.as_pointer() == pointer), None)


def _area(window, pointer):
    if window is None or pointer is None:
        return None
    return next((a for a in window.screen.areas if a.as_pointer() == pointer), None)


def undo(entry):
    """Remove the timer, status text, header text and cursor that ``entry`` recorded.

    Returns how many of them were removed.
    """
    removed = 0
    window = _window(entry.window) if entry.window is not None else None
    wm = bpy.context.window_manager
    if entry.timer is not None:
        if window is not None:           # a closed window took its timers with it
            wm.event_timer_remove(entry.timer)
            removed += 1
        entry.timer = None
    if window is not None:
        with bpy.context.temp_override(window=window):
            if entry.status:
                bpy.context.workspace.status_text_set(None)
                removed += 1
            area = _area(window, entry.header_area)
            if area is not None:
                area.header_text_set(None)
                removed += 1
        if entry.cursor:
            window.cursor_modal_restore()
            removed += 1
    entry.status, entry.header_area, entry.cursor = False, None, False
    return removed


def end(op):
    """Undo and forget what operator ``op`` set up (its normal end)."""
    entry = _live.pop(id(op), None)
    return undo(entry) if entry is not None else 0


def clear_all():
    """Undo everything every running modal set up (add-on disabled). Returns the count."""
    entries = list(_live.values())
    _live.clear()
    return sum(undo(e) for e in entries)


def live_count():
    return len(_live)


# ---------------------------------------------------------------------------
# Esc

OWN_PREFIX = "STRAIN_MORPH_OT_"


def _inside(region, x, y):
    return region.x <= x < region.x + region.width and region.y <= y < region.y + region.height


def esc_cancels(context, event, area_pointer):
    """Whether Esc cancels a running solve: only over the area that started it, and only
    when nothing else could want the key.

    True when the mouse is over the main region of the area that started the solve
    (the 3D View whose sidebar has the button, or the Properties editor for the Shape
    Keys menu; not over its header, toolbar or sidebar),
    no other modal operator runs in the
    window (transform, knife, ...), and animation is not playing (Esc stops playback).
    Everywhere else Esc passes through; the panel's and status bar's Cancel always work.
    """
    window = getattr(context, "window", None)
    if window is None or area_pointer is None:
        return False
    screen = window.screen
    if getattr(screen, "is_animation_playing", False):
        return False
    for op in getattr(window, "modal_operators", ()):
        if not op.bl_idname.startswith(OWN_PREFIX):
            return False
    area = _area(window, area_pointer)
    if area is None:
        return False
    x, y = event.mouse_x, event.mouse_y
    # headers, toolbar and sidebar may overlap the main region: over them Esc is theirs
    if any(r.type != 'WINDOW' and r.width > 1 and _inside(r, x, y) for r in area.regions):
        return False
    return any(r.type == 'WINDOW' and _inside(r, x, y) for r in area.regions)
