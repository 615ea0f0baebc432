"""One build step pyproject.toml cannot state: the configs (configs/*.yaml, kept at the top
of the repository) are copied into the wheel as package data, omni_hil/configs/, so an
installed omni-hil finds them by name (``--config real-omni``, ``extends: default.yaml``).
A checkout and an editable install read configs/ itself (omni_hil.config.loading)."""

from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

HERE = Path(__file__).resolve().parent
CONFIGS = sorted((HERE / "configs").glob("*.yaml"))
TARGET = Path("omni_hil", "configs")


class build_py_with_configs(build_py):
    def run(self) -> None:
        super().run()
        if getattr(self, "editable_mode", False):     # the source tree's configs/ is found as it is
            return
        target = Path(self.build_lib) / TARGET
        self.mkpath(str(target))
        for src in CONFIGS:
            self.copy_file(str(src), str(target / src.name), preserve_mode=False)

    def get_outputs(self, include_bytecode: bool = True) -> list[str]:
        extra = [] if getattr(self, "editable_mode", False) else [
            str(Path(self.build_lib) / TARGET / src.name) for src in CONFIGS]
        return super().get_outputs(include_bytecode) + extra


setup(cmdclass={"build_py": build_py_with_configs})
