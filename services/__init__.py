"""The coordinator: REST API, dashboard and the scheduler's driver (dispatch, sweeper).

Imports `shared` (never its simulation), never `workers`, JAX or MuJoCo.
"""
