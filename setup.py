"""Build the optional compiled kernels (plain C, loaded with ctypes; no numpy headers needed)."""
from setuptools import Extension, setup

setup(
    ext_modules=[
        Extension(
            "spacearm.native._kernels",
            sources=["src/spacearm/native/kernels.c", "src/spacearm/native/svd.c"],
            depends=["src/spacearm/native/svf.h", "src/spacearm/native/kernels.h"],
            extra_compile_args=["-O3", "-std=c99"],
            optional=True,
        )
    ]
)
