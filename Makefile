# Two commands set up a fresh Debian 12 machine (as root or with sudo):
#   make run    install what is missing, build, run the default demo
#   make test   install what is missing, then every test
#   make install   the binary to $(PREFIX)/bin (default /usr/local; PREFIX=~/.local)
SHELL := /bin/bash
APT_PACKAGES := build-essential pkg-config clang libclang-dev cmake \
	libopencv-dev libopencv-contrib-dev \
	gstreamer1.0-plugins-base gstreamer1.0-plugins-good gstreamer1.0-tools \
	gstreamer1.0-libav libgstreamer1.0-dev libgstreamer-plugins-base1.0-dev \
	fonts-dejavu-core fuzzylite poppler-utils \
	libsqlite3-dev libusb-1.0-0-dev python3-venv
SUDO := $(shell [ "$$(id -u)" = 0 ] || echo sudo)
CARGO ?= cargo
PENDULUM := target/release/pendulum
PREFIX ?= /usr/local
# Python tools the tests compare against (tests/scripts/requirements.txt): ROS 2 bag
# writers for tests/rosbag.rs; numpy, Pillow and pupil-apriltags for tests/other_renderer.rs;
# the jsonschema validator for tests/schemas.rs
PYENV := target/pyenv
PY_REQUIREMENTS := tests/scripts/requirements.txt
# pyfuzzylite 8, the reference for the terms fuzzylite 6 lacks (tests/fuzzy_dialects.rs),
# in its own environment: it needs numpy < 2, the other tools numpy 2
FUZZYENV := target/fuzzyenv
FUZZY_REQUIREMENTS := tests/scripts/requirements-pyfuzzylite.txt
# Foxglove's own WebSocket client (@foxglove/ws-protocol, from npm) for tests/view.rs
JSENV := target/jsenv
JS_CLIENT := tests/scripts/view-client

.PHONY: deps build run test bench clean pyenv fuzzyenv jsenv install

deps:
	@missing=""; for p in $(APT_PACKAGES); do \
	  dpkg-query -W -f='$${Status}' $$p 2>/dev/null | grep -q "install ok installed" || missing="$$missing $$p"; \
	done; \
	if [ -n "$$missing" ]; then \
	  echo "installing:$$missing"; \
	  $(SUDO) apt-get update -qq && \
	  $(SUDO) env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends $$missing; \
	fi
	@command -v $(CARGO) >/dev/null || { echo "error: cargo not found; install the Rust toolchain (rustup) first" >&2; exit 1; }

build: deps
	$(CARGO) build --release --locked

run: build
	$(PENDULUM) demo --out out

install: build
	install -d "$(DESTDIR)$(PREFIX)/bin"
	install -m 755 $(PENDULUM) "$(DESTDIR)$(PREFIX)/bin/pendulum"
	@echo "installed $(DESTDIR)$(PREFIX)/bin/pendulum"

pyenv: $(PYENV)/.installed

$(PYENV)/.installed: $(PY_REQUIREMENTS) | deps
	python3 -m venv $(PYENV)
	$(PYENV)/bin/pip install --quiet --disable-pip-version-check -r $(PY_REQUIREMENTS)
	touch $@

fuzzyenv: $(FUZZYENV)/.installed

$(FUZZYENV)/.installed: $(FUZZY_REQUIREMENTS) | deps
	python3 -m venv $(FUZZYENV)
	$(FUZZYENV)/bin/pip install --quiet --disable-pip-version-check -r $(FUZZY_REQUIREMENTS)
	touch $@

# Node and npm from Debian when the machine has no npm (a machine with
# NodeSource's nodejs has npm inside it: Debian's npm package would clash)
jsenv: $(JSENV)/.installed

$(JSENV)/.installed: $(JS_CLIENT)/package.json $(JS_CLIENT)/package-lock.json | deps
	@command -v npm >/dev/null || { $(SUDO) apt-get update -qq && $(SUDO) env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends nodejs npm; }
	mkdir -p $(JSENV)
	cp $(JS_CLIENT)/package.json $(JS_CLIENT)/package-lock.json $(JSENV)/
	cd $(JSENV) && npm ci --no-audit --no-fund --loglevel=error
	touch $@

# Release: the build `make run` already made is reused, and the renderer and
# detector tests run several times faster than in debug.
test: deps pyenv fuzzyenv jsenv
	$(CARGO) test --workspace --release --locked

bench: deps
	$(CARGO) bench --workspace

clean:
	$(CARGO) clean
	rm -rf out
