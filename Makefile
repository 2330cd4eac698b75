# The two set-up commands of the README:
#   make demo   install everything and run the main job on the built-in simulator
#   make test   install the test extras and run the test suite (what CI runs)
PYTHON ?= python3.11
VENV ?= .venv
BIN := $(VENV)/bin

.PHONY: install system-packages demo test test-slow bench lint

$(BIN)/python:
	@command -v $(PYTHON) >/dev/null || { echo "mghdata needs $(PYTHON) (lerobot 0.4.4 supports Python 3.11)"; exit 1; }
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip

# System FFmpeg libraries for torchcodec (lerobot's default video backend); mghdata itself
# reads video through PyAV, which bundles its own, so a machine without apt still works.
# Debian's Chromium and chromedriver (one package version, so they match and Selenium never downloads a
# driver) for tests/test_report_pages.py, which opens every report page headless; without them it skips, saying so.
system-packages:
	@if command -v ffmpeg >/dev/null; then :; \
	elif [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
	  (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends ffmpeg >/dev/null) \
	  || echo "warning: could not install ffmpeg; torchcodec will be unavailable (PyAV still works)"; \
	else echo "note: install ffmpeg (e.g. apt-get install ffmpeg) for torchcodec; PyAV works without it"; fi
	@if command -v chromedriver >/dev/null; then :; \
	elif [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
	  (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
	     chromium chromium-driver >/dev/null) \
	  || echo "warning: could not install chromium and chromium-driver; the report-page tests will skip"; \
	else echo "note: apt-get install chromium chromium-driver for the report-page tests (they skip without them)"; fi

# djitellopy (the third-party Tello client the tests fly the emulator with) without its dependencies: it
# needs opencv-python, which would replace the headless OpenCV; the version it imports (2.5.0) needs only av, numpy.
install: $(BIN)/python system-packages
	$(BIN)/pip install --quiet -e '.[test]'
	$(BIN)/pip install --quiet --no-deps djitellopy==2.5.0

demo: install
	$(BIN)/mghdata demo --overwrite

# Two test processes per two cores (one torch thread each, see tests/conftest.py): the suite has real-time waits
# (SITL, the Tello in its namespace) that the other process fills; one module stays on one process.
test: install
	$(BIN)/python -m pytest -n auto --dist loadfile

test-slow: install
	$(BIN)/python -m pytest -m slow

bench: install
	$(BIN)/pip install --quiet -e '.[test,bench]'
	$(BIN)/python bench/bench_sim.py && $(BIN)/python bench/bench_record.py && $(BIN)/python bench/bench_convert.py \
	  && $(BIN)/python bench/bench_world_model.py && $(BIN)/python bench/bench_coverage.py --part env \
	  && $(BIN)/python bench/bench_ddpg_updates.py

lint: install
	$(BIN)/ruff check .
