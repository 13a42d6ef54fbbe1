"""RoboMorph's domain: grammar, design language, compiler, simulation, evolution.

Nothing in this package imports `services` or `workers`; JAX is imported only by
`robomorph.shared.sim`, so tools that only read or compile designs start fast.
"""
