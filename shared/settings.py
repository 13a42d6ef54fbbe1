"""One validated settings object for the coordinator, the workers and Flower.

Read from environment variables (and an optional `.env`): the coordinator, every worker
and Flower load the same values, so queue names, leases and Celery's visibility timeout
cannot drift between processes (CELERY_OPS.md §1.3). Secrets have no working defaults in
production: the server refuses to start with a placeholder. The settings hold no LLM key,
only the names of the variables that hold them (`ROBOMORPH_LLM_ENDPOINTS`).
"""

from __future__ import annotations

import ipaddress
from functools import cache
from typing import Literal

from pydantic import (
    Field,
    SecretStr,
    ValidationError,
    ValidationInfo,
    field_validator,
    model_validator,
)
from pydantic_settings import BaseSettings, SettingsConfigDict

from robomorph.shared.errors import RoboMorphError
from robomorph.shared.llm.endpoints import LLMEndpoint, check_endpoint_names, default_endpoints

PLACEHOLDERS = {"", "changeme", "change-me", "secret", "dev", "development", "placeholder", "token"}
DEV_API_TOKEN = "dev-api-token"
DEV_WORKER_TOKEN = "dev-worker-token"

Access = Literal["token", "open"]


def is_loopback(host: str) -> bool:
    """Whether a bind address is reachable from this machine only."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


class SettingsError(RoboMorphError):
    code = "bad_settings"


class Settings(BaseSettings):
    # an empty variable counts as unset (compose passes `${VAR:-}` through as "")
    model_config = SettingsConfigDict(
        env_file=".env", extra="ignore", frozen=True, env_ignore_empty=True
    )

    database_url: str = Field(default="sqlite:///robomorph.db", alias="DATABASE_URL")
    redis_url: str = Field(default="redis://127.0.0.1:6379/0", alias="REDIS_URL")
    api_token: SecretStr = Field(default=SecretStr(DEV_API_TOKEN), alias="ROBOMORPH_API_TOKEN")
    worker_token: SecretStr = Field(
        default=SecretStr(DEV_WORKER_TOKEN), alias="ROBOMORPH_WORKER_TOKEN"
    )
    coordinator_url: str = Field(default="http://127.0.0.1:8000", alias="ROBOMORPH_COORDINATOR_URL")
    environment: Literal["development", "production"] = Field(
        default="development", alias="ROBOMORPH_ENV"
    )
    cors_origins: str = Field(
        default="", alias="ROBOMORPH_CORS_ORIGINS"
    )  # comma-separated; empty: off

    # who may read the public API (`read_access_for`): None is token in production or
    # off loopback, open in development on loopback
    read_access: Access | None = Field(default=None, alias="ROBOMORPH_READ_ACCESS")
    read_token: SecretStr | None = Field(default=None, alias="ROBOMORPH_READ_TOKEN")
    metrics_access: Access | None = Field(default=None, alias="ROBOMORPH_METRICS_ACCESS")
    # request bodies: the public API (a RunConfig is a few kB) and worker uploads (videos)
    max_body_bytes: int = Field(default=256 * 1024, ge=1024, alias="ROBOMORPH_MAX_BODY_BYTES")
    max_upload_bytes: int = Field(
        default=64 * 1024 * 1024, ge=1024, alias="ROBOMORPH_MAX_UPLOAD_BYTES"
    )

    # the LLM endpoints runs may use: name -> {"base_url", "key_env"}, as JSON; the first is
    # a run's default. Unset: "openai" at OPENAI_BASE_URL (else OpenAI) with OPENAI_API_KEY
    openai_base_url: str | None = Field(default=None, alias="OPENAI_BASE_URL")
    llm_endpoints: dict[str, LLMEndpoint] = Field(
        default_factory=dict, alias="ROBOMORPH_LLM_ENDPOINTS", validate_default=True
    )

    # the most proposals (LLM calls) of one run in flight at once, whatever the run asks
    # (its `evolution.proposals_in_flight`)
    proposals_in_flight_max: int = Field(
        default=64, ge=1, le=1024, alias="ROBOMORPH_PROPOSALS_IN_FLIGHT_MAX"
    )

    # leases and timers (seconds)
    lease_s: float = Field(default=120.0, gt=0, alias="ROBOMORPH_LEASE_S")
    heartbeat_s: float = Field(default=15.0, gt=0, alias="ROBOMORPH_HEARTBEAT_S")
    dispatch_timeout_s: float = Field(default=600.0, gt=0, alias="ROBOMORPH_DISPATCH_TIMEOUT_S")
    sweep_s: float = Field(default=2.0, gt=0, alias="ROBOMORPH_SWEEP_S")
    # resend tasks not picked up for this long (messages lost with a broker restart)
    resend_s: float = Field(default=60.0, gt=0, alias="ROBOMORPH_RESEND_S")
    worker_offline_s: float = Field(default=60.0, gt=0, alias="ROBOMORPH_WORKER_OFFLINE_S")
    max_attempts: int = Field(default=3, ge=1, le=20, alias="ROBOMORPH_MAX_ATTEMPTS")
    eval_soft_time_limit_s: float = Field(default=3300.0, gt=0, alias="ROBOMORPH_EVAL_SOFT_LIMIT_S")
    eval_time_limit_s: float = Field(default=3600.0, gt=0, alias="ROBOMORPH_EVAL_LIMIT_S")
    generate_time_limit_s: float = Field(default=900.0, gt=0, alias="ROBOMORPH_GENERATE_LIMIT_S")

    @property
    def visibility_timeout_s(self) -> float:
        """Redis redelivers unacked messages after this: longer than the longest task."""
        return 2 * max(self.eval_time_limit_s, self.generate_time_limit_s)

    @property
    def cors_origin_list(self) -> list[str]:
        return [o.strip() for o in self.cors_origins.split(",") if o.strip()]

    def read_access_for(self, host: str) -> Access:
        """Who may read when serving on `host`: the setting, else `token` in production or
        on an address others can reach, `open` in development on loopback."""
        if self.read_access is not None:
            return self.read_access
        if self.environment == "production" or not is_loopback(host):
            return "token"
        return "open"

    @property
    def read_credential(self) -> str:
        """The token a command-line client reads with: the read token, else the API token."""
        return (self.read_token or self.api_token).get_secret_value()

    @field_validator("llm_endpoints")
    @classmethod
    def _endpoints(cls, value: dict[str, LLMEndpoint], info: ValidationInfo) -> dict:
        if not value:
            return default_endpoints(info.data.get("openai_base_url"))
        check_endpoint_names(value)
        return value

    @model_validator(mode="after")
    def _secrets(self) -> Settings:
        tokens = [
            ("ROBOMORPH_API_TOKEN", self.api_token),
            ("ROBOMORPH_WORKER_TOKEN", self.worker_token),
        ]
        if self.read_token is not None:
            tokens.append(("ROBOMORPH_READ_TOKEN", self.read_token))
        raws = [value.get_secret_value() for _, value in tokens]
        if len(set(raws)) != len(raws):
            # one token for two roles would let a worker read and write the public API
            raise ValueError(f"{', '.join(n for n, _ in tokens)} must all be different")
        if self.environment == "production":
            for name, value in tokens:
                raw = value.get_secret_value()
                if (
                    raw.lower() in PLACEHOLDERS
                    or raw in (DEV_API_TOKEN, DEV_WORKER_TOKEN)
                    or len(raw) < 16
                ):
                    raise ValueError(
                        f"{name} must be set to a real secret (16+ characters) when ROBOMORPH_ENV=production"
                    )
        if self.eval_soft_time_limit_s >= self.eval_time_limit_s:
            raise ValueError("ROBOMORPH_EVAL_SOFT_LIMIT_S must be below ROBOMORPH_EVAL_LIMIT_S")
        return self


def describe(exc: ValidationError) -> str:
    """A settings error without the values given (they include the tokens)."""
    parts = []
    for error in exc.errors():
        where = ".".join(str(p) for p in error.get("loc", ()))
        parts.append(f"{where}: {error.get('msg', '')}" if where else error.get("msg", ""))
    return "; ".join(parts)


@cache
def get_settings() -> Settings:
    try:
        return Settings()
    except ValidationError as exc:
        raise SettingsError(describe(exc)) from None
