"""The three top folders install as one import package, `robomorph`: `shared/` as
`robomorph.shared`, `services/` as `robomorph.services`, `workers/` as `robomorph.workers`
(pyproject.toml holds everything else). Nothing else is installed at the top level, so no
`shared`, `services` or `workers` of another project or a user's own folder shadows them."""

from setuptools import find_namespace_packages, setup

TOP = ("shared", "services", "workers")
PYCACHE = ["__pycache__", "*.__pycache__"]

setup(
    # namespace discovery, as pyproject's `packages.find` did: the data folders
    # (services/static, shared/evolution/prompts, shared/grammar/data) are packages too
    packages=[
        f"robomorph.{top}{'.' + sub if sub else ''}"
        for top in TOP
        for sub in ("", *find_namespace_packages(top, exclude=PYCACHE))
    ],
    package_dir={f"robomorph.{top}": top for top in TOP},
)
