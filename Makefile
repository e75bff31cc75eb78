# The two commands of the README: `make demo` and `make test`. Both set the machine up first
# (Debian packages, fixtures), idempotently.
.PHONY: setup demo test lint bench

setup:
	bash scripts/setup.sh

demo: setup
	cargo run --release --quiet -- demo

lint:
	cargo fmt --check
	cargo clippy --all-targets --quiet -- -D warnings

# With backtraces, as robot engineers run: a panic's report then takes long enough to show if it
# ever delays the base's stop again (tests/it/base.rs, the driver that panics mid-turn).
test: setup lint
	RUST_BACKTRACE=1 cargo test --quiet

# The benches print their figures and write them into docs/benchmarks.md.
bench: setup
	cargo run --release --quiet -- bench --markdown docs/benchmarks.md audio
	cargo run --release --quiet -- bench --markdown docs/benchmarks.md base
	cargo run --release --quiet -- bench --markdown docs/benchmarks.md vision
	cargo run --release --quiet -- bench --markdown docs/benchmarks.md pipeline
	cargo run --release --quiet -- bench --markdown docs/benchmarks.md remote
	# 200 generated meetings through both pipelines: hours on 2 cores.
	cargo run --release --quiet -- bench --markdown docs/benchmarks.md eval
