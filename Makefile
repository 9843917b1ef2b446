# The two commands of the README: `make demo` and `make test`.
.PHONY: setup demo test bench clean screenshots

setup:
	@bash scripts/setup.sh

demo: setup
	.venv/bin/envydepth demo -o envydepth-demo

test: setup
	.venv/bin/ruff check . && QT_QPA_PLATFORM=offscreen .venv/bin/python -m pytest -q

bench: setup
	.venv/bin/python benchmarks/bench_extract.py

screenshots: setup
	QT_QPA_PLATFORM=offscreen .venv/bin/python -m envydepth_usd.ui.screenshots docs

clean:
	rm -rf envydepth-demo .pytest_cache
