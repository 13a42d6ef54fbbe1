"""The worker <-> coordinator protocol (`messages`) and the evaluation result it carries
(`result`). Importable without the simulation stack."""

from robomorph.shared.protocol.messages import PROTOCOL
from robomorph.shared.protocol.result import EvaluationResult

__all__ = ["PROTOCOL", "EvaluationResult"]
