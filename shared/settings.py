"""One validated settings object for the coordinator, the workers and Flower.

Read from environment variables (and an optional `.env`): the coordinator, every worker
and Flower load the same values, so queue names, leases and Celery's visibility timeout
cannot drift between processes (CELERY_OPS.md §1.3). Secrets have no working defaults in
production: the server refuses to start with a placeholder.
"""

from __future__ import annotations

from functools import cache
from typing import Literal

from pydantic import Field, SecretStr, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

PLACEHOLDERS = {"", "changeme", "change-me", "secret", "dev", "development", "placeholder", "token"}
DEV_API_TOKEN = "dev-api-token"
DEV_WORKER_TOKEN = "dev-worker-token"


class Settings(BaseSettings):
    model_config = SettingsConfigDict(env_file=".env", extra="ignore", frozen=True)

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

    @model_validator(mode="after")
    def _secrets(self) -> Settings:
        if self.environment == "production":
            for name, value in (
                ("ROBOMORPH_API_TOKEN", self.api_token),
                ("ROBOMORPH_WORKER_TOKEN", self.worker_token),
            ):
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


@cache
def get_settings() -> Settings:
    return Settings()
