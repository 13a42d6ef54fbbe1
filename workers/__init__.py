"""Celery app and tasks (thin adapters over domain functions), GPU worker bootstrap.

Imports `shared`, never `services`. The Celery processes never import JAX: simulation
runs in a spawned evaluator process (`robomorph.shared.coordination.evaluator_process`) that stays
warm between designs.
"""
