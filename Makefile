# Every target installs what it needs into .venv itself: a fresh machine needs only python3 and make.
# Installs come from the lock (requirements-lock.txt): the versions CI passed with are the ones a
# new machine gets. pip and setuptools come from it too, and the project is built with that
# setuptools (--no-build-isolation), so nothing an install runs is newer than the lock.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
LOCK := requirements-lock.txt
OUT ?= out
PIP_INSTALL = -m pip install -q --disable-pip-version-check

# The real ArduCopter SITL for tests/autopilot/ when its binary stands beside the checkout
# (../shared/ardupilot/, see its README); a DELAYGCS_ARDUPILOT_SITL set by the user wins.
# Without it those tests are skipped, saying so.
ifeq ($(origin DELAYGCS_ARDUPILOT_SITL),undefined)
ifneq ($(wildcard ../shared/ardupilot/arducopter),)
export DELAYGCS_ARDUPILOT_SITL := $(abspath ../shared/ardupilot/arducopter)
endif
endif

.PHONY: demo test test-latest lint lock bench compose-test fuzz campaign clean

$(VENV)/bin/python:
	$(PYTHON) -m venv $(VENV)

# $(call locked,EXTRAS): pip and setuptools, then the project with EXTRAS, all from the lock
# (EXTRAS through a variable: make's call splits its arguments at commas)
TEST_EXTRAS := [test,bench]
define locked
	$(PY) $(PIP_INSTALL) -c $(LOCK) pip setuptools
	$(PY) $(PIP_INSTALL) -c $(LOCK) --no-build-isolation -e '.$(1)'
endef

$(VENV)/.run-installed: pyproject.toml $(LOCK) | $(VENV)/bin/python
	$(call locked,)
	touch $@

$(VENV)/.test-installed: pyproject.toml $(LOCK) | $(VENV)/bin/python
	$(call locked,$(TEST_EXTRAS))
	touch $@ $(VENV)/.run-installed

$(VENV)/.campaign-installed: pyproject.toml $(LOCK) | $(VENV)/bin/python
	$(call locked,[campaign])
	touch $@

$(VENV)/.compose-installed: pyproject.toml $(LOCK) | $(VENV)/bin/python
	$(call locked,[compose])
	touch $@ $(VENV)/.run-installed

demo: $(VENV)/.run-installed
	$(VENV)/bin/delaygcs demo --once --out $(OUT)/demo

# The browser test drives Debian's Chromium; install it where apt is there and we are root.
$(VENV)/.browser-installed: | $(VENV)/bin/python
	@if [ ! -x /usr/bin/chromium ] && command -v apt-get >/dev/null 2>&1 && [ "$$(id -u)" = 0 ]; then \
		echo "installing Debian's chromium for the browser test"; \
		apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null; \
	fi
	touch $@

lint: $(VENV)/.test-installed
	$(VENV)/bin/ruff check gcs vehicle_sim api tests bench docker
	$(VENV)/bin/ruff format --check gcs vehicle_sim api tests bench docker
	$(VENV)/bin/mypy gcs vehicle_sim api

# $(call suite,PYTHON): the whole test suite. Most tests wait on real time (UDP, simulators,
# uvicorn), so five workers share the two cores (three left them about half idle: 448 s
# against 351 s with five, same tests passing); the timing-sensitive ones (marked
# serial) run afterwards with nothing else: one by one, then the autopilot SITL flights side
# by side (each waits ~40 s for ArduCopter's EKF, and three light flights leave the cores
# idle enough for their timing checks).
define suite
	$(1) -m pytest -q -n 5 --dist loadfile -m "not serial"
	$(1) -m pytest -q -m "serial and not autopilot"
	$(1) -m pytest -q -n 3 --dist load -m "serial and autopilot"
endef

test: lint $(VENV)/.browser-installed
	$(call suite,$(PY))

# The same suite on the newest releases pyproject.toml allows (not part of CI): a fresh venv,
# no lock. A failure here is what the next `make lock` would bring in.
LATEST := .venv-latest
test-latest: $(VENV)/.browser-installed
	rm -rf $(LATEST)
	$(PYTHON) -m venv $(LATEST)
	$(LATEST)/bin/python $(PIP_INSTALL) --upgrade pip setuptools
	$(LATEST)/bin/python $(PIP_INSTALL) -e '.$(TEST_EXTRAS)'
	$(LATEST)/bin/python -m pip freeze --exclude delaygcs > $(LATEST)/freeze.txt
	$(call suite,$(LATEST)/bin/python)

# Regenerate the lock from pyproject.toml: every extra resolved together, newest releases, in a
# scratch venv; then `make test` and commit requirements-lock.txt if it passes.
LOCK_VENV := .venv-lock
lock:
	rm -rf $(LOCK_VENV)
	$(PYTHON) -m venv $(LOCK_VENV)
	$(LOCK_VENV)/bin/python $(PIP_INSTALL) --upgrade pip setuptools
	$(LOCK_VENV)/bin/python $(PIP_INSTALL) '.[test,bench,campaign,compose]'
	{ echo "# The lock of delaygcs: every runtime, test, bench, campaign and compose dependency at"; \
	  echo "# the exact version CI passed with. Made by 'make lock' from pyproject.toml on"; \
	  echo "# $$($(LOCK_VENV)/bin/python -c 'import platform as p; print("Python", p.python_version(), p.system(), p.machine())'); every make target installs with -c from it."; \
	  $(LOCK_VENV)/bin/python -m pip freeze --all --exclude delaygcs; } > $(LOCK).new
	mv $(LOCK).new $(LOCK)
	rm -rf $(LOCK_VENV)

# The docker compose stack under a real container engine (installs one if none is there).
compose-test: $(VENV)/.compose-installed
	bash docker/compose-test.sh

# Long runs behind the README's figures (several minutes each).
fuzz: $(VENV)/.test-installed
	$(PY) -m bench.fuzz_long --datagrams 1000000 --endpoint-datagrams 200000

campaign: $(VENV)/.campaign-installed
	$(VENV)/bin/delaygcs campaign --missions 1000 --workers 2 --out $(OUT)/campaign
	$(VENV)/bin/delaygcs campaign --missions 1000 --workers 1 --out $(OUT)/campaign-1-worker
	$(VENV)/bin/delaygcs campaign --missions 1000 --workers 2 --estimator delayed_output \
		--position-noise-m 0.2 --out $(OUT)/campaign-output-noise
	$(VENV)/bin/delaygcs campaign --missions 1000 --workers 2 --solver daqp --out $(OUT)/campaign-daqp

bench: $(VENV)/.test-installed
	$(VENV)/bin/delaygcs bench all

clean:
	rm -rf $(VENV) $(LATEST) $(LOCK_VENV) $(OUT) .pytest_cache .mypy_cache .ruff_cache
