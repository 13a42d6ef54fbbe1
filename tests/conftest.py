"""Shared test data: RoboGrammar's four published best designs (ROBOGRAMMAR.md §6)."""

import pytest

from shared.compiler.render import choose_gl_backend

choose_gl_backend()  # as the CLI does: before anything imports mujoco (EGL when headless)

import shared.sim  # noqa: E402,F401  (sets the CPU XLA flag MJX needs before JAX starts)

ROBOGRAMMAR_DESIGNS = {
    "ridged": [0, 7, 1, 13, 1, 2, 16, 12, 13, 6, 4, 19, 4, 17, 5, 3, 2, 16, 4, 5, 18, 9, 8, 9, 9, 8],
    "flat": [0, 12, 7, 1, 12, 3, 10, 1, 3, 1, 12, 12, 1, 3, 10, 2, 16, 8, 1, 3, 12, 4, 1, 3, 2, 12, 18, 9, 18, 8, 5, 5, 1, 12, 6, 3],
    "gap": [0, 1, 1, 7, 1, 6, 10, 3, 2, 4, 10, 10, 3, 16, 4, 16, 18, 2, 5, 16, 8, 4, 8, 8, 18, 4, 5, 15, 9, 8, 8],
    "frozen": [0, 1, 1, 1, 6, 7, 10, 11, 13, 2, 4, 3, 4, 16, 8, 14, 4, 8, 3, 15, 15, 5, 3, 9, 8],
}


@pytest.fixture(scope="session")
def grammar():
    from shared.grammar import load_grammar

    return load_grammar()
