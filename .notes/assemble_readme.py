import re, pathlib
root = pathlib.Path('/work/main')
tpl = (root/'.notes/README-template.md').read_text()
def sections(name):
    text = (root/'.notes'/name).read_text()
    parts = re.split(r'^(## .*)$', text, flags=re.M)
    out = {}
    for i in range(1, len(parts), 2):
        out[parts[i][3:].strip()] = parts[i+1].strip('\n')
    return out
def demote(s):  # ## inside -> ###
    return re.sub(r'^(#+) ', lambda m: '#' + m.group(1) + ' ', s, flags=re.M)
n3a, n4, n5, n6 = (sections(f) for f in ['README-3a.md','README-4.md','README-5.md','README-6.md'])
def get(d, prefix):
    for k, v in d.items():
        if k.startswith(prefix):
            return v
    raise KeyError(prefix)
install = "## Install (artists)\n\n" + get(n5, 'Install') 
panel = ("## In Blender\n\n### The panel\n\n" + demote(get(n4, 'In Blender')) + "\n\n### Headless: `blender -b`\n\n" + demote(get(n4, 'Headless'))
         + "\n\n### Scripting: `strain_morph.api`\n\n" + demote(get(n4, 'Scripting')) + "\n\n### Testing against Blender 4.2\n\n" + get(n4, 'Testing against'))
cli = ("## Command line\n\n" + get(n3a, 'Command line') + "\n\n### Resolution (the solver's tet mesh)\n\n" + get(n3a, 'Resolution')
       + "\n\n### Cache\n\n" + get(n3a, 'Cache') + "\n\n### Responsiveness\n\n" + get(n3a, 'Responsiveness'))
how = get(n6, 'How it works')
extra = """- **Large tet meshes are slow.** SciPy has no sparse Cholesky; on a 17,000-vertex tet mesh a
  frame takes several seconds (see Performance). The add-on's own solver meshes are small
  (default resolution 20: 1,200-4,000 tet vertices).
- **Soft modes.** Some morphs have nearly energy-free directions half way (the twisted rod at
  t = 0.5): the solver stops when further decrease is negligible and the warm start keeps the frame
  next to the previous one, so the animation stays smooth, but the exact in-between shape there is
  not unique.
- **Automatic A, B, C** follow the paper's rule (A near the centre, B and C far along the principal
  axes). When the far end moves a lot (a curling trunk) the whole body turns with it as a rigid
  motion mid-way; pick A, B, C on a part that moves little for such shapes (the demo does).
- **A few inverted tets** can remain after the target fit on dirty or tight meshes (0-8 of about
  4,500 on the cat and camel); they are left out of the solve and the result's warnings say so.
- **Solve time varies with the tet mesh.** fTetWild's output differs from run to run; one camel tet
  mesh out of three needed 15x longer to solve (frames near t = 0.8 converging slowly). The cache
  keeps a good mesh once you have it."""
limits = "## Limitations\n\n" + get(n6, 'Limitations') + "\n" + extra
build = "## Building the extension (developers)\n\n" + get(n5, 'Building')
perf = (root/'.notes/README-perf.md').read_text() if (root/'.notes/README-perf.md').exists() else "## Performance\n\nPERF"
quality = (root/'.notes/README-3b.md').read_text() if (root/'.notes/README-3b.md').exists() else ""
quality = re.sub(r'^# .*\n', '', quality)
out = (tpl.replace('INSTALL_SECTION', install).replace('PANEL_SECTION', panel).replace('CLI_SECTION', cli)
       .replace('HOW_SECTION', how).replace('PERF_SECTION', perf + "\n\n" + build).replace('QUALITY_SECTION', quality)
       .replace('LIMITS_SECTION', limits))
(root/'README.md').write_text(out)
print(len(out.splitlines()), 'lines')
