# The two commands of the README: `make demo` and `make test`.
.PHONY: setup demo test bench clean screenshots wheel

setup:
	@bash scripts/setup.sh

demo: setup
	.venv/bin/envydepth demo -o envydepth-demo

test: setup
	.venv/bin/ruff check . && QT_QPA_PLATFORM=offscreen .venv/bin/python -m pytest -q

bench: setup
	.venv/bin/python benchmarks/bench_extract.py

# dist/envydepth_usd-*.whl: `pip install` it into any environment (build/ is
# removed first: setuptools would ship modules left there from an older tree)
wheel: setup
	rm -rf build
	.venv/bin/python -m pip wheel --no-deps --no-build-isolation -w dist .

screenshots: setup
	QT_QPA_PLATFORM=offscreen .venv/bin/python -m envydepth_usd.ui.screenshots docs

clean:
	rm -rf envydepth-demo .pytest_cache build dist
