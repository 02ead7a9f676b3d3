# shearlab: the two set-up commands are `make run` and `make test`.
# Everything is built once, in release mode, and reused by run, test and bench.

CARGO ?= cargo

.PHONY: run example test test-deps fuzz-api bench bench-scipy fmt lint build openapi web browser-test

NPM ?= npm
WEB_SOURCES := $(wildcard web/src/*) web/index.html web/vite.config.js web/package.json

# The dashboard (web/, npm) is built into web/dist, which the binary embeds at compile time
# (src/api/web.rs); touching that file makes cargo embed the new build.
web/node_modules/.package-lock.json: web/package-lock.json
	cd web && $(NPM) ci
web/dist/index.html: web/node_modules/.package-lock.json $(WEB_SOURCES)
	cd web && $(NPM) run build
	touch src/api/web.rs
web: web/dist/index.html

build: web
	$(CARGO) build --release --locked

# Serves the API with the embedded defaults: http://127.0.0.1:8080, SQLite file
# data/shearlab.db (created and migrated), one worker per core plus a fast lane.
run: build
	$(CARGO) run --release --locked -- serve

# The example job through the CLI, no server.
example: build
	$(CARGO) run --release --locked -- run examples/sweep-045.json

# Everything: formatting, lints, unit, property and black-box tests, the dashboard in a
# real Chromium (Playwright) against the release binary, then the API fuzzing. `test-deps`
# first brings what the tests need when it is missing (Chromium, Node, schemathesis; see
# .ci/test-deps.sh), or stops at once with the command to run.
# (The browser tests reuse the binary `cargo test` just built: `cargo build` would compile
# the crate once more, without the dev-dependencies' features.)
test: test-deps web lint
	$(CARGO) test --release --locked
	cd web && SHEARLAB_BIN=$(CURDIR)/target/release/shearlab $(NPM) test
	$(MAKE) --no-print-directory fuzz-api

test-deps:
	bash .ci/test-deps.sh

# schemathesis against the server's own OpenAPI document (needs the release binary).
fuzz-api:
	PATH=$(CURDIR)/target/ci-venv/bin:$$PATH bash .ci/fuzz-api.sh

# Playwright (playwright-core) drives /usr/bin/chromium against `shearlab serve` on a
# temporary database; screenshots go to target/screenshots/.
browser-test: test-deps build
	cd web && SHEARLAB_BIN=$(CURDIR)/target/release/shearlab $(NPM) test

lint:
	$(CARGO) fmt --all -- --check
	$(CARGO) clippy --release --locked --all-targets -- -D warnings

bench: build
	$(CARGO) run --release --locked -- bench gw
	$(CARGO) bench --locked --bench serve

# Rewrite api/openapi.yaml from the code (a test checks they agree).
openapi: build
	$(CARGO) run --release --locked -- openapi > api/openapi.yaml

fmt:
	$(CARGO) fmt --all

# Whole processes side by side: `shearlab run` against a scipy RK45 script doing the same GW
# sweep (benches/gw_vs_scipy.py); numpy and scipy go into target/bench-venv.
bench-scipy: build
	[ -x target/bench-venv/bin/python ] || python3 -m venv target/bench-venv
	target/bench-venv/bin/python -m pip install --quiet --disable-pip-version-check -r benches/requirements.txt
	target/bench-venv/bin/python benches/gw_vs_scipy.py target/release/shearlab target/bench-venv/bin/python benches/gw-sweep-37x1000.json --repeat 10
