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

test: setup lint
	cargo test --quiet

# The benches print their figures and write them into docs/benchmarks.md.
bench: setup
	cargo run --release --quiet -- bench --markdown docs/benchmarks.md audio
	cargo run --release --quiet -- bench --markdown docs/benchmarks.md base
	cargo run --release --quiet -- bench --markdown docs/benchmarks.md vision
	cargo run --release --quiet -- bench --markdown docs/benchmarks.md pipeline
	cargo run --release --quiet -- bench --markdown docs/benchmarks.md remote
	# 200 generated meetings through both pipelines: hours on 2 cores.
	cargo run --release --quiet -- bench --markdown docs/benchmarks.md eval
