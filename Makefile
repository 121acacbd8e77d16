# The two commands a newcomer runs (see README.md):
#   make demo   set everything up from a fresh clone and run the quick MetaWorld campaign end to end
#   make test   run the whole test suite (what .ci/run runs)

CARGO ?= cargo
BIN := target/release/agentic-robot
DEMO_OBJECTIVE := examples/metaworld-quick/objective.yaml
DEMO_RUN := examples/metaworld-quick/runs/quick

.PHONY: demo test setup build bench

setup:
	@scripts/setup.sh

build: setup
	$(CARGO) build --release --locked

demo: build
	@scripts/demo.sh $(BIN) $(DEMO_OBJECTIVE) $(DEMO_RUN)

test: setup
	$(CARGO) fmt --check
	$(CARGO) clippy --release --locked --workspace --all-targets --features failpoints -- -D warnings
	$(CARGO) test --release --locked --workspace --features failpoints
	$(CARGO) fmt --check --manifest-path skills-wasm/Cargo.toml --all
	$(CARGO) clippy --release --locked --manifest-path skills-wasm/Cargo.toml --target wasm32-unknown-unknown -- -D warnings
	$(CARGO) test --release --locked --doc --manifest-path skills-wasm/Cargo.toml -p agentic-skill-sdk

bench: build
	$(BIN) bench resume
