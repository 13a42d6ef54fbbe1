"""The LLM design generator (paper §Method: "design_new, reason_new <- LLM(prompt_system,
prompt_user, fewshots)").

All requests of a generation go out concurrently through one `ChatClient` (its
concurrency cap, retries, timeouts and budget apply). Each reply is cut into design and
reasoning by `extract_design`; a reply with no readable design becomes an invalid
proposal carrying the raw reply and the error, which the loop records and skips.

Optional repair round (`repair_round`, off by default: the paper has none): a reply
whose design is unreadable or fails the checker is sent back once, as the original
conversation plus the model's reply plus the checker's error (`prompts/repair.v1.txt`),
and the second reply is used. Token usage and cost include both calls.

Endpoint: the run's `llm_endpoint` / `llm_base_url` is resolved against the allowed
endpoints (`robomorph.shared.llm.endpoints.resolve_endpoint`) when the client is built, that is, in
the process that calls; one that is not allowed raises `EndpointNotAllowed`
(`llm_endpoint_not_allowed`) before anything is sent, which the service records as the
slot's failed proposal.

Budget: the generator keeps the run's spend (`spent_usd`, seeded from the state when a
run is resumed in another process), or is given what it may spend (`budget_usd`: the
share of the run's budget the coordinator reserved for one slot, `proposal_cost_bound`).
When nothing is left, no request is sent and every proposal fails with
`llm_budget_exceeded`; the client's exact budget stops a batch that would cross it.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from typing import Any, Protocol

from robomorph.shared.design import DEFAULT_LIMITS, Limits, parse_design, validate_design
from robomorph.shared.errors import GenerationError, RoboMorphError
from robomorph.shared.evolution.config import EvolutionConfig
from robomorph.shared.evolution.prompts import Prompt, build_repair_prompt
from robomorph.shared.evolution.records import GenerationRequest, Proposal
from robomorph.shared.grammar import Grammar, load_grammar
from robomorph.shared.llm import (
    LLM_BUDGET_EXCEEDED,
    ChatClient,
    ChatResult,
    LLMConfig,
    extract_design,
)
from robomorph.shared.llm.config import (
    BASE_URL_ENV,
    TOKENS_PER_MESSAGE,
    call_cost_bound,
    cost_usd,
    prompt_token_bound,
)
from robomorph.shared.llm.endpoints import LLMEndpoint, default_endpoints, resolve_endpoint

# OpenAI takes a 64-bit seed, but some compatible servers want a 32-bit one.
_SEED_RANGE = 2**31


class ChatBackend(Protocol):
    """What the generator needs of a client (`robomorph.shared.llm.ChatClient` is one)."""

    def complete_many(
        self,
        batch: Sequence[Sequence[dict[str, str]]],
        *,
        seeds: Sequence[int | None] | None = None,
    ) -> list[ChatResult]: ...


def _add_cost(a: float | None, b: float | None) -> float | None:
    return None if a is None or b is None else a + b


class LLMGenerator:
    """Designs from a chat model. `endpoints` are the allowed LLM endpoints (the
    settings' `llm_endpoints`; default: OpenAI, or `OPENAI_BASE_URL`, with
    `OPENAI_API_KEY`). `client` replaces the one built from the config (model, endpoint,
    temperature, remaining budget); `llm_config` replaces the config used to build it.
    Close the generator to close a client it built."""

    name = "llm"

    def __init__(
        self,
        config: EvolutionConfig,
        grammar: Grammar | None = None,
        *,
        client: ChatBackend | None = None,
        llm_config: LLMConfig | None = None,
        endpoints: Mapping[str, LLMEndpoint] | None = None,
        spent_usd: float = 0.0,
        budget_usd: float | None = None,
        limits: Limits = DEFAULT_LIMITS,
    ) -> None:
        self.config = config
        self.grammar = grammar or load_grammar()
        self.limits = limits
        self.spent_usd = spent_usd
        self._budget = config.budget_usd if budget_usd is None else spent_usd + budget_usd
        self._client = client
        self._llm_config = llm_config
        self._endpoints = endpoints
        self._owns_client = False

    # -- client ---------------------------------------------------------------------------

    def endpoint(self) -> LLMEndpoint:
        """The allowed endpoint the config asks for; `EndpointNotAllowed` if there is none."""
        endpoints = self._endpoints
        if endpoints is None:
            endpoints = default_endpoints(os.environ.get(BASE_URL_ENV))
        _, endpoint = resolve_endpoint(
            endpoints, name=self.config.llm_endpoint, base_url=self.config.llm_base_url
        )
        return endpoint

    def llm_config(self, endpoint: LLMEndpoint | None = None) -> LLMConfig:
        """The client settings this generator builds its client with."""
        if self._llm_config is not None:
            return self._llm_config
        settings: dict[str, Any] = {
            "model": self.config.llm_model,
            "temperature": self.config.temperature,
            "max_tokens": self.config.llm_max_tokens,
        }
        if endpoint is not None:
            settings["base_url"] = endpoint.base_url
        if self._budget is not None:
            settings["budget_usd"] = max(0.0, self._budget - self.spent_usd)
        return LLMConfig(**settings)

    def _backend(self) -> ChatBackend:
        if self._client is None:
            endpoint = self.endpoint()  # checked here, in the process that sends the key
            self._client = ChatClient(self.llm_config(endpoint), endpoint=endpoint)
            self._owns_client = True
        return self._client

    def close(self) -> None:
        if self._owns_client and isinstance(self._client, ChatClient):
            self._client.close()
        self._client = None
        self._owns_client = False

    def __enter__(self) -> LLMGenerator:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    # -- generating -----------------------------------------------------------------------

    @property
    def budget_spent(self) -> bool:
        return self._budget is not None and self.spent_usd >= self._budget

    def generate(self, requests: Sequence[GenerationRequest], *, seed: int) -> list[Proposal]:
        if not requests:
            return []
        if self.budget_spent:
            message = f"budget of ${self.config.budget_usd:g} spent (${self.spent_usd:.4f}); request not sent"  # fmt: skip
            return [
                Proposal.failed(r.slot, LLM_BUDGET_EXCEEDED, message, prompt=r.prompt)
                for r in requests
            ]
        backend = self._backend()
        prompts = [r.prompt for r in requests]
        seeds = [r.seed % _SEED_RANGE for r in requests]
        results = backend.complete_many([p.as_messages() for p in prompts], seeds=seeds)
        proposals = [
            _read(r.slot, p, res) for r, p, res in zip(requests, prompts, results, strict=True)
        ]
        if self.config.repair_round:
            proposals = self._repair(requests, proposals, backend)
        self.spent_usd += sum(p.cost_usd or 0.0 for p in proposals)
        return proposals

    def _problem(self, proposal: Proposal) -> tuple[str, str | None] | None:
        """The checker's complaint about a proposal the model could fix, or None."""
        if proposal.raw is None:
            return None  # no reply at all (transport error, budget): nothing to repair
        if proposal.design_text is None:
            return proposal.error_message or proposal.error_code or "no design found", None
        try:
            validate_design(parse_design(proposal.design_text), self.grammar, self.limits)
        except RoboMorphError as exc:
            return exc.one_line(), getattr(exc, "excerpt", None)
        return None

    def _repair(
        self, requests: Sequence[GenerationRequest], proposals: list[Proposal], backend: ChatBackend
    ) -> list[Proposal]:
        todo: list[tuple[int, Prompt, str]] = []
        for i, proposal in enumerate(proposals):
            problem = self._problem(proposal)
            if problem is None:
                continue
            error, excerpt = problem
            assert proposal.prompt is not None and proposal.raw is not None
            todo.append(
                (i, build_repair_prompt(proposal.prompt, proposal.raw, error, excerpt), error)
            )
        if not todo:
            return proposals
        seeds = [(requests[i].seed + 1) % _SEED_RANGE for i, _, _ in todo]
        results = backend.complete_many([p.as_messages() for _, p, _ in todo], seeds=seeds)
        out = list(proposals)
        for (i, prompt, error), result in zip(todo, results, strict=True):
            first = proposals[i]
            second = _read(first.slot, prompt, result)
            usage = {
                "prompt_tokens": first.prompt_tokens + second.prompt_tokens,
                "completion_tokens": first.completion_tokens + second.completion_tokens,
                "cost_usd": _add_cost(first.cost_usd, second.cost_usd),
                "first_error": error,
            }
            if second.raw is None:
                # The repair call itself failed: keep the first reply, so the loop records
                # the design's own error.
                out[i] = first.model_copy(update=usage)
            else:
                out[i] = second.model_copy(update={**usage, "repaired": True})
        return out


# A repair request re-sends the conversation with the reply and the checker's error: its
# bound counts a reply of max_tokens at this many bytes a token, and the error's bytes.
_REPAIR_BYTES_PER_TOKEN = 4
_REPAIR_ERROR_BYTES = 4000


def proposal_cost_bound(config: EvolutionConfig, prompt: Prompt) -> float | None:
    """The most one proposal's LLM calls can cost (USD): its request's bound, and with
    `repair_round` a repair request's; None for a model without a price. What the
    coordinator reserves of a run's budget for a slot; a repair that would need more
    than is left of it is not sent."""
    llm = LLMGenerator(config).llm_config()
    messages = prompt.as_messages()
    most = call_cost_bound(llm, messages)
    if most is None:
        return None
    if config.repair_round:
        reply = _REPAIR_BYTES_PER_TOKEN * llm.max_tokens + _REPAIR_ERROR_BYTES
        tokens = prompt_token_bound(messages) + reply + 2 * TOKENS_PER_MESSAGE
        most += cost_usd(llm.model, tokens, llm.max_tokens, llm.prices) or 0.0
    return most


def _read(slot: int, prompt: Prompt, result: ChatResult) -> Proposal:
    """One chat result as a proposal."""
    usage = {
        "prompt": prompt,
        "prompt_tokens": result.prompt_tokens,
        "completion_tokens": result.completion_tokens,
        "cost_usd": result.cost_usd,
    }
    if result.error_code is not None:
        return Proposal.failed(
            slot,
            result.error_code,
            result.error_message or result.error_code,
            raw=result.text,
            **usage,
        )
    try:
        extracted = extract_design(result.text)
    except GenerationError as exc:
        return Proposal.failed(slot, exc.code, exc.message, raw=result.text, **usage)
    return Proposal(
        slot=slot,
        design_text=extracted.design_text,
        reasoning=extracted.reasoning,
        raw=extracted.raw,
        **usage,
    )
