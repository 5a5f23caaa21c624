# Strain Morph: one virtual environment (.venv) serves tests, demo and tools.
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
PYTEST_ARGS ?=

.PHONY: venv test demo clean

venv: $(STAMP)

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --upgrade --quiet pip
	$(PY) -m pip install --quiet -e ".[test]" "bpy==5.0.1"
	touch $(STAMP)

test: $(STAMP)
	$(PY) -m pytest $(PYTEST_ARGS)

clean:
	rm -rf $(VENV) out dist build .pytest_cache

# ---- the demo: bake, render and plot a bundled pair (assets/), headless with bpy ----
# make demo PAIR=twist   (pairs: trunk twist bend grow suzanne)   DEMO_ARGS="--size 800"
PAIR ?= trunk
DEMO_ARGS ?=
demo: $(STAMP)
	$(PY) tools/demo.py --pair $(PAIR) --out out $(DEMO_ARGS)

# ---- the installable extension (blender_manifest.toml, tools/) ----
.PHONY: wheels extension

# Download exactly the wheels pinned in tools/wheels.lock into wheels/ (sha256-checked).
wheels: $(STAMP)
	$(PY) tools/fetch_wheels.py

# Validate and build dist/strain_morph-<version>-<blender range>-<platform>.zip with
# Blender's own blender_ext.py (shipped in the bpy wheel); prints the zips and sizes.
extension: wheels $(STAMP)
	$(PY) tools/build_extension.py

# ---- the Blender tests against the oldest supported Blender (4.2 LTS) ----
# A second virtual environment with bpy 4.2 (about 350 MB download); tests/blender only.
.PHONY: test-blender42
VENV42  ?= .venv42
PY42    := $(VENV42)/bin/python
STAMP42 := $(VENV42)/.installed

$(STAMP42): pyproject.toml
	$(PYTHON) -m venv $(VENV42)
	$(PY42) -m pip install --upgrade --quiet pip
	$(PY42) -m pip install --quiet -e ".[test]" "bpy==4.2.*"
	touch $(STAMP42)

test-blender42: $(STAMP42)
	$(PY42) -m pytest tests/blender $(PYTEST_ARGS)
