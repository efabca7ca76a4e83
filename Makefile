# rebot-lerobot: `make setup`, `make test`, `make demo`, `make lint`.
# Everything the project needs is installed from here, on a fresh machine, including system packages
# when run as root. lerobot 0.6.1 needs Python >= 3.12: we use python3.12 on PATH, else pyenv's.

SHELL := /bin/bash
VENV ?= .venv
PY := $(VENV)/bin/python
SHARED ?= $(abspath ../shared)
TORCH_VERSION ?= 2.11.0
# What `make setup` installs: torch pinned to the build lerobot 0.6.1 accepts (a CUDA wheel; runs on CPU), the
# project with its test, training and Ray extras (Ray: `push --executor ray`, and its tests run), and the
# evaluation envs (lerobot_env_rebot, a LeRobot env plugin that lerobot-eval finds by its name).
REQUIREMENTS := torch==$(TORCH_VERSION) -e ".[dev,train,ray]" -e envs
# uv installs the same packages from the same index as pip, with parallel downloads: `make setup` on a fresh
# clone with empty caches took 54.4 s with uv and 274.0 s with pip (README, "Two commands"). uv reads no pip.conf:
# where packages must come from a pip-configured mirror, `make setup INSTALLER=pip`.
INSTALLER ?= uv
UV_VERSION ?= 0.13.15
ifeq ($(filter $(INSTALLER),uv pip),)
$(error INSTALLER must be uv or pip, got '$(INSTALLER)')
endif

# Tests and the demo run offline and headless; the robot models come from ../shared when present.
export HF_HUB_OFFLINE ?= 1
export MUJOCO_GL ?= egl
ifneq ($(wildcard $(SHARED)/menagerie),)
export MENAGERIE_ROOT ?= $(SHARED)/menagerie
endif

# Prefer 3.12, the version lerobot 0.6.1 is tested on; accept a newer one when that is all there is.
PYTHON312 := $(shell for p in python3.12 \
	$$(command -v pyenv >/dev/null 2>&1 && ls -d $$(pyenv root)/versions/3.12*/bin/python 2>/dev/null | sort -V | tail -1) \
	python3 python3.13; do command -v $$p >/dev/null 2>&1 && $$p -c 'import sys; sys.exit(sys.version_info < (3, 12))' 2>/dev/null && { command -v $$p; break; }; done)

# Debian packages: EGL for headless MuJoCo, FFmpeg 5 shared libraries for torchcodec's decoder.
APT_PACKAGES := libegl1 libegl-mesa0 libgl1-mesa-dri libavutil57 libavcodec59 libavformat59 \
	libavdevice59 libavfilter8 libswscale6 libswresample4

.PHONY: setup system-deps test lint format demo clean

setup: system-deps $(VENV)/.installed

system-deps:
	@missing=$$(for p in $(APT_PACKAGES); do dpkg-query -W -f='$${Status}' $$p 2>/dev/null | grep -q "ok installed" || echo $$p; done); \
	if [ -n "$$missing" ]; then \
		if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
			echo "installing system packages: $$missing"; \
			apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $$missing >/dev/null; \
		else \
			echo "warning: missing system packages ($$missing); install them with apt-get as root" >&2; \
		fi; \
	fi

$(VENV)/.installed: pyproject.toml envs/pyproject.toml
	@test -n "$(PYTHON312)" || { echo "error: no Python >= 3.12 found (tried python3.12, pyenv 3.12, python3, python3.13)" >&2; exit 1; }
	@echo "using $(PYTHON312)"
	test -x $(PY) || $(PYTHON312) -m venv $(VENV)
ifeq ($(INSTALLER),uv)
	$(PY) -m pip install -q "uv==$(UV_VERSION)" && $(PY) -m uv pip install --python $(PY) -q $(REQUIREMENTS) || \
		{ echo "error: installing with uv failed (above); uv reads no pip.conf: where packages come from a mirror" \
		"configured for pip, run: make setup INSTALLER=pip" >&2; exit 1; }
else
	$(PY) -m pip install -q -U pip
	# torch first: pip's resolver then never weighs another torch against lerobot's pins
	$(PY) -m pip install -q torch==$(TORCH_VERSION)
	$(PY) -m pip install -q $(REQUIREMENTS)
endif
	$(PY) -m pip check
	touch $@

test: setup
	$(PY) -m pytest -q

lint: setup
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

format: setup
	$(VENV)/bin/ruff format .
	$(VENV)/bin/ruff check --fix .

# The main job on the embedded default: ReBot synthesis on the shared real Bridge sample when
# ../shared is present, else on sample episodes the project renders itself. Writes a LeRobot v3
# dataset and an HTML report under outputs/demo.
DEMO_OUT ?= outputs/demo
DEMO_OBJECTS_SHARED ?= carrot,green_cube,coke_can
DEMO_OBJECTS_GENERATED ?= green_cube,can,cube:0.035:blue
# Two worker processes: the cold job is registration-bound and per episode (99.9 s against 151.2 s with one on
# this 2-core machine, benchmarks/throughput.py), at about twice the memory (two processes of ~1.3 GB).
DEMO_WORKERS ?= 2
demo: setup
	@set -e; \
	if [ -d "$(SHARED)/data/bridge_v2" ]; then \
		echo "demo: real Bridge sample from $(SHARED)/data/bridge_v2"; \
		$(PY) -m rebot_lerobot.convert samples $(SHARED)/data/bridge_v2 --preset bridge --out $(DEMO_OUT)/source --overwrite --no-progress; \
		objects=$(DEMO_OBJECTS_SHARED); \
	else \
		echo "demo: ../shared is absent; rendering the project's own sample episodes"; \
		$(PY) -m rebot_lerobot.sample --out $(DEMO_OUT)/source --overwrite; \
		objects=$(DEMO_OBJECTS_GENERATED); \
	fi; \
	$(PY) -m rebot_lerobot.push --source $(DEMO_OUT)/source --objects $$objects --per-episode 3 \
		--workers $(DEMO_WORKERS) --out $(DEMO_OUT)/rebot --report $(DEMO_OUT)/report --overwrite; \
	echo "dataset: $(DEMO_OUT)/rebot   report: $(DEMO_OUT)/report/index.html"

clean:
	rm -rf $(VENV) outputs .pytest_cache .ruff_cache
