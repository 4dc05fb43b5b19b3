"""Build holo2d's compiled core: the Cython kernels ``src/holo2d/**/_*.pyx``, with OpenMP.

Everything else is in pyproject.toml.  A machine without a C compiler gets one
line that says so and how to fix it, instead of a compiler traceback.
"""
import glob
import os
import sys

from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext

OPENMP = ["-fopenmp"]
# no -march=native and no fast-math: the same bytes on every machine (SPEC §6)
COMPILE = ["-O3", "-fno-fast-math", "-ffp-contract=off", *OPENMP]


class BuildCore(build_ext):
    """build_ext that names a missing compiler in one line."""

    def run(self):
        try:
            super().run()
        except Exception as exc:  # setuptools/distutils raise their own CompileError types
            if "CompileError" in type(exc).__name__ or "ExecError" in type(exc).__name__ \
                    or isinstance(exc, OSError):
                sys.exit("holo2d: the compiled core needs a C compiler with OpenMP (gcc, or clang "
                         "with libomp); install one (Debian: apt-get install gcc) and run pip "
                         f"install again ({type(exc).__name__}: {exc})")
            raise


def extensions():
    from Cython.Build import cythonize

    sources = sorted(glob.glob(os.path.join("src", "holo2d", "**", "_*.pyx"), recursive=True))
    exts = [Extension(os.path.splitext(os.path.relpath(s, "src"))[0].replace(os.sep, "."), [s],
                      extra_compile_args=COMPILE, extra_link_args=OPENMP) for s in sources]
    return cythonize(exts, language_level=3, quiet=True)


setup(ext_modules=extensions(), cmdclass={"build_ext": BuildCore})
