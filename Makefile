# shearlab: the two set-up commands are `make run` and `make test`.
# Everything is built once, in release mode, and reused by run, test and bench.

CARGO ?= cargo

.PHONY: run test bench fmt lint build

build:
	$(CARGO) build --release --locked

# Runs the example job (the service issue turns this into `shearlab serve`).
run: build
	$(CARGO) run --release --locked -- run examples/sweep-045.json

# Everything: formatting, lints, unit, property and black-box tests.
test: lint
	$(CARGO) test --release --locked

lint:
	$(CARGO) fmt --all -- --check
	$(CARGO) clippy --release --locked --all-targets -- -D warnings

bench: build
	$(CARGO) run --release --locked -- bench gw

fmt:
	$(CARGO) fmt --all
