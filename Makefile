# shearlab: the two set-up commands are `make run` and `make test`.
# Everything is built once, in release mode, and reused by run, test and bench.

CARGO ?= cargo

.PHONY: run example test bench fmt lint build openapi

build:
	$(CARGO) build --release --locked

# Serves the API with the embedded defaults: http://127.0.0.1:8080, SQLite file
# data/shearlab.db (created and migrated), one worker per core plus a fast lane.
run: build
	$(CARGO) run --release --locked -- serve

# The example job through the CLI, no server.
example: build
	$(CARGO) run --release --locked -- run examples/sweep-045.json

# Everything: formatting, lints, unit, property and black-box tests.
test: lint
	$(CARGO) test --release --locked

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
