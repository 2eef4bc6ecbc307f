# BumpLab: `make demo` and `make test` are the two commands; each builds what it needs.
PYTHON ?= python3
PYTHON313 ?= /root/.pyenv/versions/3.13.0/bin/python3
PYTEST_ARGS ?=
BLENDER_EXT = $(firstword $(wildcard .venv/lib/python3.*/site-packages/bpy/*/scripts/addons_core/bl_pkg/cli/blender_ext.py))

.PHONY: setup setup-5.0 setup-5.3 test test-4.5 test-5.0 test-5.3 test-all demo package clean

setup:
	@$(PYTHON) tools/make_venv.py --venv .venv --lock locks/blender-4.5.txt --python $(PYTHON)

setup-5.0:
	@$(PYTHON) tools/make_venv.py --venv .venv-5.0 --lock locks/blender-5.0.txt --python $(PYTHON)

test: test-4.5

test-4.5: setup
	.venv/bin/python -m pytest tests $(PYTEST_ARGS)

test-5.0: setup-5.0
	.venv-5.0/bin/python -m pytest tests $(PYTEST_ARGS)

# The newest Blender needs Python 3.13; a machine without it skips this leg and says so.
test-5.3:
	@$(PYTHON) tools/make_venv.py --venv .venv-5.3 --lock locks/blender-5.3.txt --python $(PYTHON313) --optional; \
	status=$$?; \
	if [ $$status -eq 3 ]; then echo "test-5.3: SKIPPED (set PYTHON313=/path/to/python3.13)"; exit 0; fi; \
	if [ $$status -ne 0 ]; then exit $$status; fi; \
	.venv-5.3/bin/python -m pytest tests $(PYTEST_ARGS)

test-all: test-4.5 test-5.0 test-5.3

demo: setup
	.venv/bin/bumplab demo

package: setup
	@mkdir -p dist
	.venv/bin/python $(BLENDER_EXT) build --source-dir . --output-dir dist
	.venv/bin/python $(BLENDER_EXT) validate dist/bumplab-*.zip

clean:
	rm -rf dist out .pytest_cache
