"""Build the compiled energy kernel (a plain C shared object loaded by ctypes)."""
from setuptools import Extension, setup

setup(
    ext_modules=[
        Extension(
            "petsheet.energy._ckernel",
            sources=["petsheet/energy/_ckernel.c"],
            extra_compile_args=["-O3", "-std=c99", "-fno-math-errno"],
        ),
        # petsheet's L-BFGS: its fused vector passes (petsheet/solve/lbfgs.py).
        Extension(
            "petsheet.solve._qnkernel",
            sources=["petsheet/solve/_qnkernel.c"],
            depends=["petsheet/solve/_qnpasses.h"],
            extra_compile_args=["-O3", "-std=c99", "-fno-math-errno", "-ffp-contract=off"],
        ),
    ]
)
