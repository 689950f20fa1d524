"""Maps the top-level folders under the `superflow` import namespace (see pyproject.toml for why)."""

from setuptools import find_packages, setup

_ROOTS = {"superflow.schemas": "schemas", "superflow.pipeline": "pipeline", "superflow.trainer": "trainer",
          "superflow.synth": "synth"}


def _packages() -> tuple[list[str], dict[str, str]]:
    packages = ["superflow"]
    package_dir = {"superflow": "superflow"}
    for name, folder in _ROOTS.items():
        packages.append(name)
        package_dir[name] = folder
        for sub in find_packages(folder):
            packages.append(f"{name}.{sub}")
            package_dir[f"{name}.{sub}"] = f"{folder}/{sub.replace('.', '/')}"
    return packages, package_dir


_PACKAGES, _PACKAGE_DIR = _packages()
setup(packages=_PACKAGES, package_dir=_PACKAGE_DIR)
