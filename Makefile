# petsheet: set-up, run, test, bench.  `make run` and `make test` work on a fresh
# Debian 12 machine as root: they install the apt packages and the venv once.
SHELL := /bin/bash
VENV  := .venv
PY    := $(VENV)/bin/python
APT_PACKAGES := python3-petsc4py python3-slepc4py python3-mpi4py python3-h5py-mpi python3-meshio \
                python3-matplotlib python3-scipy python3-pytest python3-hypothesis \
                python3-venv python3-dev python3-setuptools python3-pip gcc
PETSC_DIR ?= /usr/lib/petscdir/petsc3.18/x86_64-linux-gnu-real
export PETSC_DIR
# Debian's slepc4py (stability analysis) is found through SLEPC_DIR, like petsc4py.
SLEPC_DIR ?= /usr/lib/slepcdir/slepc3.18/x86_64-linux-gnu-real
export SLEPC_DIR
export OMPI_ALLOW_RUN_AS_ROOT := 1
export OMPI_ALLOW_RUN_AS_ROOT_CONFIRM := 1
# Keep BLAS single-threaded: the parallelism is MPI's.
export OMP_NUM_THREADS := 1
export OPENBLAS_NUM_THREADS := 1
MPIRUN := mpirun --oversubscribe
NP ?= 2
# The user guide (`make docs`): Sphinx with MyST Markdown, numpydoc and the furo theme.
DOC_PACKAGES := python3-sphinx python3-myst-parser python3-numpydoc furo
SPHINXOPTS ?= -W --keep-going -n -q

.PHONY: setup run test test-serial test-mpi bench bench-full mutate docs clean

# Stamp files make set-up idempotent: each step runs once.
.stamp-apt:
	@if ! dpkg -s $(APT_PACKAGES) >/dev/null 2>&1; then \
	  echo "== installing Debian packages"; \
	  apt-get update -qq && DEBIAN_FRONTEND=noninteractive \
	  apt-get install -y -qq --no-install-recommends $(APT_PACKAGES) >/dev/null; \
	fi
	@touch $@

.stamp-apt-docs:
	@if ! dpkg -s $(DOC_PACKAGES) >/dev/null 2>&1; then \
	  echo "== installing Debian packages for the guide"; \
	  apt-get update -qq && DEBIAN_FRONTEND=noninteractive \
	  apt-get install -y -qq --no-install-recommends $(DOC_PACKAGES) >/dev/null; \
	fi
	@touch $@

$(VENV)/.stamp: .stamp-apt pyproject.toml setup.py petsheet/energy/_ckernel.c petsheet/solve/_qnkernel.c petsheet/solve/_qnpasses.h
	@echo "== creating $(VENV)"
	@test -x $(PY) || /usr/bin/python3 -m venv --system-site-packages $(VENV)
	@# Debian's petsc4py is found only with PETSC_DIR set: set it for every venv python.
	@echo "import os; os.environ.setdefault('PETSC_DIR', '$(PETSC_DIR)'); os.environ.setdefault('SLEPC_DIR', '$(SLEPC_DIR)')" \
	  > $$($(PY) -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')/00-petsheet-petsc.pth
	@$(PY) -m pip install -q --no-build-isolation --no-deps -e .
	@touch $@

setup: $(VENV)/.stamp

run: setup
	$(MPIRUN) -n $(NP) $(VENV)/bin/petsheet

test: setup
	$(PY) -m pytest -q tests

bench: setup
	$(PY) benchmarks/run.py --quick

bench-full: setup
	$(PY) benchmarks/run.py --full

# Each deliberate fault of tools/mutate.py must make the suite fail (not part of `make test`).
mutate: setup
	$(PY) tools/mutate.py --doc docs/robustness.md

# The guide, warnings as errors; HTML in docs/_build/html (index.html).
docs: setup .stamp-apt-docs
	$(PY) -m sphinx -b html $(SPHINXOPTS) -d docs/_build/doctrees docs docs/_build/html

clean:
	rm -rf $(VENV) .stamp-apt .stamp-apt-docs docs/_build build *.egg-info petsheet/energy/*.so
