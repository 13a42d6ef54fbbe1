"""The three top folders install as one import package, `robomorph`: `shared/` as
`robomorph.shared`, `services/` as `robomorph.services`, `workers/` as `robomorph.workers`
(pyproject.toml holds everything else). Nothing else is installed at the top level, so no
`shared`, `services` or `workers` of another project or a user's own folder shadows them."""

from setuptools import find_packages, setup

TOP = ("shared", "services", "workers")

setup(
    packages=[
        f"robomorph.{top}{'.' + sub if sub else ''}"
        for top in TOP
        for sub in ("", *find_packages(top))
    ],
    package_dir={f"robomorph.{top}": top for top in TOP},
)
