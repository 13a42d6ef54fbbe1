"""Design to MuJoCo: links (from `robomorph.shared.grammar.build_links`) to MJCF XML on a terrain.

`compile_links(links, terrain, options) -> str` is pure and needs neither MuJoCo nor
JAX; the XML contract is in `robomorph.shared.compiler.mjcf`'s docstring, the terrains and their
parameters in `robomorph.shared.compiler.terrains`. `robomorph.shared.compiler.render.render_png` (MuJoCo,
offscreen OpenGL) is imported on demand.
"""

from robomorph.shared.compiler.design import (  # noqa: E402  (needs mjcf)
    compile_design,
    compile_for_evaluation,
    design_links,
)
from robomorph.shared.compiler.mjcf import (
    ACTUATIONS,
    RG_TO_MJ,
    ROOT_QUAT,
    CompileOptions,
    compile_links,
    link_masses,
    rest_extents,
    root_position,
)
from robomorph.shared.compiler.terrains import (
    PAPER_TERRAINS,
    TERRAINS,
    Terrain,
    TerrainGeom,
    UnknownTerrainError,
    get_terrain,
    terrain_names,
)

__all__ = [
    "ACTUATIONS",
    "PAPER_TERRAINS",
    "RG_TO_MJ",
    "ROOT_QUAT",
    "TERRAINS",
    "CompileOptions",
    "Terrain",
    "TerrainGeom",
    "UnknownTerrainError",
    "compile_design",
    "compile_for_evaluation",
    "compile_links",
    "design_links",
    "get_terrain",
    "link_masses",
    "rest_extents",
    "root_position",
    "terrain_names",
]
