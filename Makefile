# Strain Morph: one virtual environment (.venv) serves tests, demo and tools.
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
PYTEST_ARGS ?=

.PHONY: venv test demo clean

venv: $(STAMP)

$(STAMP): pyproject.toml Makefile
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --upgrade --quiet pip
	$(PY) -m pip install --quiet -e ".[test]" "bpy==5.0.1"
	touch $(STAMP)

test: $(STAMP)
	$(PY) -m pytest $(PYTEST_ARGS)

clean:
	rm -rf $(VENV) out dist build .pytest_cache

# ---- targets owned by later issues are appended below this line ----

# demo (issue 6): bake, render and plot a bundled pair (assets/), headless with bpy.
# make demo PAIR=twist   (pairs: trunk twist bend grow suzanne)   DEMO_ARGS="--resolution 800"
PAIR ?= trunk
DEMO_ARGS ?=
demo: $(STAMP)
	$(PY) tools/demo.py --pair $(PAIR) --out out $(DEMO_ARGS)

# ---- issue 5: installable extension (blender_manifest.toml, tools/) ----
.PHONY: wheels extension

# Download exactly the wheels pinned in tools/wheels.lock into wheels/ (sha256-checked).
wheels: $(STAMP)
	$(PY) tools/fetch_wheels.py

# Validate and build dist/strain_morph-<version>-<blender range>-<platform>.zip with
# Blender's own blender_ext.py (shipped in the bpy wheel); prints the zips and sizes.
extension: wheels $(STAMP)
	$(PY) tools/build_extension.py
