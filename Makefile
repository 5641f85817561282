# Two commands for a fresh machine: `make demo` and `make test`.
# Both create or refresh .venv first (`make venv` does only that).
# Where a ROS 2 Jazzy install is sourced (ROS_DISTRO=jazzy), the venv sees its
# rclpy through --system-site-packages; elsewhere ROS 2 Jazzy comes from the
# PyPI wheels in requirements-ros.txt.

PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.srcseek-stamp
REQS := requirements.txt requirements-test.txt requirements-ros.txt

ifeq ($(ROS_DISTRO),jazzy)
VENV_FLAGS := --system-site-packages
ROS_REQS :=
else
VENV_FLAGS :=
ROS_REQS := -r requirements-ros.txt
endif

.PHONY: venv demo test lint bench clean

venv: $(STAMP)

$(STAMP): $(REQS)
	test -x $(PY) || $(PYTHON) -m venv $(VENV_FLAGS) $(VENV)
	$(PY) -m pip install --disable-pip-version-check -q $(ROS_REQS) \
		-r requirements.txt -r requirements-test.txt
	touch $(STAMP)

demo: $(STAMP)
	$(PY) -m srcseek_ros demo

test: $(STAMP)
	$(PY) -m pytest -q -rfER --durations=25 test

lint: $(STAMP)
	$(PY) -m pytest -q test/test_flake8.py test/test_pep257.py

bench: $(STAMP)
	$(PY) -m srcseek_ros bench --out docs/bench

clean:
	rm -rf $(VENV) build install log .pytest_cache
