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
limits = "## Limitations\n\n" + get(n6, 'Limitations') + "\n\nLIMITS_EXTRA"
build = "## Building the extension (developers)\n\n" + get(n5, 'Building')
perf = (root/'.notes/README-perf.md').read_text() if (root/'.notes/README-perf.md').exists() else "## Performance\n\nPERF"
quality = (root/'.notes/README-3b.md').read_text() if (root/'.notes/README-3b.md').exists() else ""
quality = re.sub(r'^# .*\n', '', quality)
out = (tpl.replace('INSTALL_SECTION', install).replace('PANEL_SECTION', panel).replace('CLI_SECTION', cli)
       .replace('HOW_SECTION', how).replace('PERF_SECTION', perf + "\n\n" + build).replace('QUALITY_SECTION', quality)
       .replace('LIMITS_SECTION', limits))
(root/'README.md').write_text(out)
print(len(out.splitlines()), 'lines')
