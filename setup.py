"""Copies kernels/ into the package at build time, so that an installed
pygraf_cl builds exactly the sources the C library embeds."""
import glob
import os
import shutil

from setuptools import setup
from setuptools.command.build_py import build_py

ROOT = os.path.dirname(os.path.abspath(__file__))


class BuildWithKernels(build_py):
    def run(self):
        super().run()
        target = os.path.join(self.build_lib, "pygraf_cl", "kernels")
        os.makedirs(target, exist_ok=True)
        for path in glob.glob(os.path.join(ROOT, "kernels", "*.cl*")):
            shutil.copy2(path, target)


setup(cmdclass={"build_py": BuildWithKernels})
