"""Fixtures for the LLM client tests: a fake provider, a known secret key, client factory."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any

import pytest
from fake_openai import FAST, FakeOpenAI, use_fake_key

from robomorph.shared.llm import ChatClient, LLMConfig


@pytest.fixture
def api_key(monkeypatch: pytest.MonkeyPatch) -> str:
    return use_fake_key(monkeypatch)


@pytest.fixture
def fake_openai() -> Iterator[FakeOpenAI]:
    with FakeOpenAI() as server:
        yield server


@pytest.fixture
def make_client(api_key: str, fake_openai: FakeOpenAI) -> Iterator[Callable[..., ChatClient]]:
    """Build clients aimed at the fake server with fast timeouts; closed at teardown."""
    clients: list[ChatClient] = []

    def build(**overrides: Any) -> ChatClient:
        settings = {"base_url": fake_openai.base_url, **FAST, **overrides}
        client = ChatClient(LLMConfig(**settings))
        clients.append(client)
        return client

    yield build
    for client in clients:
        client.close()
