# The two commands of the README: `make demo` and `make test`.
.PHONY: setup demo test bench clean

setup:
	@bash scripts/setup.sh

demo: setup
	.venv/bin/envydepth demo -o envydepth-demo

test: setup
	QT_QPA_PLATFORM=offscreen .venv/bin/python -m pytest -q

bench: setup
	.venv/bin/python benchmarks/bench_extract.py

clean:
	rm -rf envydepth-demo .pytest_cache
