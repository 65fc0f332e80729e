# Two targets, each sets itself up on a fresh Debian machine with Python 3.11:
#   make demo   the main job on the embedded clips
#   make test   the test suite
PYTHON ?= python3
VENV   := .venv
STAMP  := $(VENV)/.installed-stamp
DEV_STAMP := $(VENV)/.installed-dev-stamp

.PHONY: demo test test-fast leaderboard llvm sandbox mediapipe method-envs bytecode clean

# uv (installed into the venv from PyPI) resolves and installs in seconds; plain pip is the fallback.
# anny is installed --no-deps: only its CC0 MakeHuman data is read (bench/body/human.py), never its torch code.
# The demo needs the package only; the tests add the dev extras (pytest, ruff, the interop checkers).
# The venv's bytecode is compiled once here (about 17 s on 2 cores): methods run sealed with the venv
# mounted read-only (bench/sealed.py), where Python cannot cache what they import, and uv, unlike pip,
# leaves no bytecode, so with PYTHONDONTWRITEBYTECODE set every process compiled matplotlib, pandas and
# the rest from source again (importing the report and the runner: 3.6-4.8 s without, 2.0-2.7 s with;
# the cold quick run, `mocapbench run --preset quick`: 61.0-64.6 s without, 56.6-57.5 s with). async.py files
# are Python 2 (PyOpenGL's; `async` is a keyword): not importable, so not compiled.
COMPILE_VENV = $(VENV)/bin/python -m compileall -q -j 0 -x '/async\.py$$' \
	  $$($(VENV)/bin/python -c "import sysconfig; print(sysconfig.get_paths()['purelib'])") >/dev/null \
	  || echo "warning: some of the venv's modules did not compile; they are compiled again on each import"
$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	if $(VENV)/bin/python -m pip install -q --disable-pip-version-check uv; then \
	  $(VENV)/bin/uv pip install --python $(VENV)/bin/python -q -e . && \
	  $(VENV)/bin/uv pip install --python $(VENV)/bin/python -q --no-deps anny==0.6.2; \
	else \
	  $(VENV)/bin/python -m pip install -q --disable-pip-version-check -e . && \
	  $(VENV)/bin/python -m pip install -q --disable-pip-version-check --no-deps anny==0.6.2; \
	fi
	$(COMPILE_VENV)
	touch $(STAMP)

# anny's COCO-17 keypoint regressor (a torch zip) as a small npz, read without torch
# (bench/body/keypoints.py): converted once here, beside the anny install it comes from.
COCO_NPZ := $(VENV)/share/mocapbench/coco17.npz
$(COCO_NPZ): $(STAMP)
	$(VENV)/bin/python -m bench.body.keypoints $(COCO_NPZ)

$(DEV_STAMP): $(STAMP) $(COCO_NPZ)
	if [ -x $(VENV)/bin/uv ]; then \
	  $(VENV)/bin/uv pip install --python $(VENV)/bin/python -q -e '.[dev]'; \
	else \
	  $(VENV)/bin/python -m pip install -q --disable-pip-version-check -e '.[dev]'; \
	fi
	$(COMPILE_VENV)
	touch $(DEV_STAMP)

# The project's own bytecode (bench/, reconstructors/), for the same reason: sealed workers import them
# from a read-only mount. Before each demo, test and leaderboard run; up-to-date files are skipped (0.2 s),
# and a stale file is only slower (Python checks each .pyc against its source and compiles a changed one).
bytecode: $(STAMP)
	@$(VENV)/bin/python -m compileall -q -j 0 bench reconstructors >/dev/null \
	  || echo "warning: bench/ or reconstructors/ did not compile; importing them will say where"

# Mitsuba's llvm_ad_rgb needs libLLVM >= 17 (15/16 crash in the path tracer).
# As root with apt and none present, install Debian's libllvm19; otherwise
# warn: rendering then falls back to scalar_rgb.
llvm:
	@if ls /usr/lib/*/libLLVM-1[7-9]*.so* /usr/lib/*/libLLVM.so.1[7-9]* /usr/lib/*/libLLVM-2[0-9]*.so* >/dev/null 2>&1; then :; \
	elif [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
	  apt-get install -y -q libllvm19 >/dev/null 2>&1 || { apt-get update -q >/dev/null 2>&1 && apt-get install -y -q libllvm19 >/dev/null 2>&1; } \
	  || echo "warning: could not install libllvm19; Mitsuba will fall back to scalar_rgb"; \
	else echo "warning: no libLLVM >= 17 found; Mitsuba will fall back to scalar_rgb"; fi

# Methods run sealed in bubblewrap sandboxes (bench/sealed.py). As root with apt and no bwrap,
# install Debian's bubblewrap; otherwise warn: methods then run in their own process, unsealed.
sandbox:
	@if command -v bwrap >/dev/null 2>&1; then :; \
	elif [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
	  apt-get install -y -q bubblewrap >/dev/null 2>&1 || { apt-get update -q >/dev/null 2>&1 && apt-get install -y -q bubblewrap >/dev/null 2>&1; } \
	  || echo "warning: could not install bubblewrap; methods will run unsealed"; \
	else echo "warning: no bwrap found; methods will run in their own process without a file-system sandbox"; fi

# The markerless detector (bench/observe/pose_detector.py) runs mediapipe 0.10.21, the last wheel that
# ships its pose models, in its own venv: it pins numpy<2, the project runs numpy 2. The wheel goes in
# --no-deps with only what mediapipe.solutions imports (not jax/jaxlib/scipy: ~350 MB instead of ~900 MB).
# uv makes the venv (no pip in it: seconds); plain venv + pip is the fallback. The closing import check
# also leaves the bytecode of what the worker imports compiled. Idempotent (stamp file); without the
# network it warns, and the mediapipe observer (the demo's markerless column) and its tests fail, saying so.
MP_VENV  := .venv-mediapipe
MP_STAMP := $(MP_VENV)/.installed-stamp
MP_DEPS  := numpy==1.26.4 protobuf==4.25.9 absl-py attrs flatbuffers opencv-python-headless==4.11.0.86 matplotlib
mediapipe: $(STAMP)
	@if [ -f $(MP_STAMP) ]; then :; \
	elif rm -rf $(MP_VENV) && \
	  { { [ -x $(VENV)/bin/uv ] && $(VENV)/bin/uv venv -q --python $(PYTHON) $(MP_VENV) && \
	      $(VENV)/bin/uv pip install --python $(MP_VENV)/bin/python -q --no-deps mediapipe==0.10.21 && \
	      $(VENV)/bin/uv pip install --python $(MP_VENV)/bin/python -q $(MP_DEPS); } || \
	    { rm -rf $(MP_VENV) && $(PYTHON) -m venv $(MP_VENV) && \
	      $(MP_VENV)/bin/python -m pip install -q --disable-pip-version-check --no-deps mediapipe==0.10.21 && \
	      $(MP_VENV)/bin/python -m pip install -q --disable-pip-version-check $(MP_DEPS); }; } && \
	  $(MP_VENV)/bin/python -c "import mediapipe as mp; mp.solutions.pose.Pose(model_complexity=1).close()" 2>/dev/null; then \
	  touch $(MP_STAMP); \
	else rm -rf $(MP_VENV); echo "warning: could not build $(MP_VENV) (mediapipe==0.10.21); the mediapipe observer and its tests will fail"; fi

# Method environments (bench/environments.py, docs/environments.md): every environment a registered method
# declares (Requirements.environment; mediapipe-world's: mediapipe==0.10.21 --no-deps + MP_DEPS + OpenEXR),
# built once with uv into the cache's envs/ folder ($$MOCAPBENCH_ENVS overrides), keyed by a hash of its pins.
# Idempotent; without the network it says which environment failed, and those methods' runs fail saying so.
method-envs: $(STAMP)
	$(VENV)/bin/python -m bench.env_setup build --all || echo "warning: a method environment could not be built; its methods' runs will fail, naming it"

# The main job: the quick preset on the embedded clips, leaderboard printed and written to reports/.
# Its rendered walk is also seen by the markerless detector, which runs in the mediapipe environment, and
# by the video method mediapipe-world, which runs in its own method environment (method-envs).
demo: $(STAMP) $(COCO_NPZ) llvm sandbox mediapipe method-envs bytecode
	$(VENV)/bin/mocapbench run --preset quick --out .mocapbench/runs/demo --report reports

test: $(DEV_STAMP) llvm sandbox mediapipe method-envs bytecode
	$(VENV)/bin/python -m pytest -q

# The published board (reports/leaderboard/, committed): the leaderboard preset, about an hour cold on
# 2 cores (mocapbench perf --estimate leaderboard predicts it first). Killed, the same command resumes:
# renders and detections from the cache, finished method runs from the run folder (--resume).
# On a cluster: the same run with --scheduler tcp://HOST:8786 (docs/scale-out.md).
leaderboard: $(STAMP) $(COCO_NPZ) llvm sandbox mediapipe method-envs bytecode
	mkdir -p reports/leaderboard
	$(VENV)/bin/mocapbench perf --estimate leaderboard --jobs 2 > reports/leaderboard/estimate.txt
	cat reports/leaderboard/estimate.txt
	$(VENV)/bin/mocapbench run --preset leaderboard --jobs 2 --resume --out .mocapbench/runs/leaderboard \
	  --report reports/leaderboard
	$(VENV)/bin/python -m bench.report.readme reports/leaderboard/leaderboard.md README.md

# The fast tier: the same set-up, the suite without the tests marked slow (make test and CI run those too).
test-fast: $(DEV_STAMP) llvm sandbox mediapipe method-envs bytecode
	$(VENV)/bin/python -m pytest -q -m "not slow"

clean:
	rm -rf $(VENV) $(MP_VENV) .mocapbench
