"""Design to MuJoCo: links (from `shared.grammar.build_links`) to MJCF XML on a terrain.

`compile_links(links, terrain, options) -> str` is pure and needs neither MuJoCo nor
JAX; the XML contract is in `shared.compiler.mjcf`'s docstring, the terrains and their
parameters in `shared.compiler.terrains`. `shared.compiler.render.render_png` (MuJoCo,
offscreen OpenGL) is imported on demand.
"""

from shared.compiler.design import (  # noqa: E402  (needs mjcf)
    compile_design,
    compile_for_evaluation,
    design_links,
)
from shared.compiler.mjcf import (
    ACTUATIONS,
    RG_TO_MJ,
    ROOT_QUAT,
    CompileOptions,
    compile_links,
    link_masses,
    rest_extents,
    root_position,
)
from shared.compiler.terrains import (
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
