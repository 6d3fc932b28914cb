"""The one settings object of a server or a headless run.

``fri serve`` and ``fri run`` build it once from their command line; anything not given there is
read from ``FRI_*`` environment variables (``FRI_TOKEN``, ``FRI_WORKERS``, …) by pydantic-settings
and then from the defaults below. Nothing else in fri_app reads the environment to decide what to
do: code below the command line receives a ``Settings`` (or the values it needs) as a parameter.
"""
from __future__ import annotations

from pathlib import Path

from pydantic import Field, SecretStr, ValidationError, field_validator, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from fri_app.common.errors import UserError
from fri_app.service.store import Retention

LOOPBACK = ("127.0.0.1", "localhost", "::1")


class Settings(BaseSettings):
    """What a server or a headless run is set up with (each field's ``description`` is its help)."""

    model_config = SettingsConfigDict(env_prefix="FRI_", extra="forbid", frozen=True)

    data_dir: Path = Field(Path("data"), description="data directory (the SQLite store and its artifacts)")
    host: str = Field("127.0.0.1", description="bind address (anything but loopback needs a token)")
    port: int = Field(8000, ge=1, le=65535, description="HTTP port")
    workers: int = Field(2, ge=1, le=64, description="worker processes for trials")
    dask: str | None = Field(None, description="run trials on a Dask cluster (tcp://host:port)")
    token: SecretStr | None = Field(None, description="token every request must send (prefer token_file: "
                                                      "a command line is visible to every user in ps)")
    token_file: Path | None = Field(None, description="file holding the token (its first line)")
    allowed_hosts: tuple[str, ...] = Field((), description="Host header names allowed besides loopback's "
                                                           "(a loopback server refuses others: DNS rebinding)")
    max_queue: int = Field(8, ge=1, le=1000, description="runs that may wait (429 beyond)")
    max_body_bytes: int = Field(1_000_000, ge=1_000, description="largest request body (413 beyond)")
    cors_origins: tuple[str, ...] = Field((), description="browser origins allowed by CORS (closed by default)")
    draw_processes: int = Field(2, ge=0, le=16, description="processes that draw new slice PNGs (0: in threads)")
    warm_workers: bool = Field(False, description="start and warm the trial workers before the first run")
    scene_host: str = Field("127.0.0.1", description="bind address of the 3-D scene (viser)")
    scene_port: int = Field(0, ge=0, le=65535, description="port of the 3-D scene (0: any free port)")
    record_dt_s: float = Field(0.05, gt=0, le=1.0, description="simulated seconds between a trial's recorded "
                                                               "samples (the replay and the dashboard show "
                                                               "the default; the brain senses every 0.05 s "
                                                               "whatever it is)")
    trial_timeout_s: float = Field(600.0, gt=0, le=86400, description="wall-clock seconds a trial may take "
                                                                      "before its worker is killed (timed_out)")
    max_store_mb: float | None = Field(None, gt=0, description="size budget of the store (507 beyond; "
                                                               "default: the disk)")
    max_analysis_gb: float | None = Field(8.0, gt=0, description="estimated analysis memory above which a "
                                                                  "run is refused (422)")
    keep_runs: int | None = Field(None, ge=1, le=1_000_000, description="retention: keep at most this many "
                                  "finished runs (the newest; pinned ones apart), deleting older ones as runs end")
    keep_days: float | None = Field(None, gt=0, le=36500, description="retention: delete finished runs (not "
                                    "pinned) this many days after they ended")
    analysis_process: bool = Field(True, description="analyse runs in a process of the server's own (a failing "
                                   "analysis fails its run, not the server); False: in the server's process")
    min_free_disk_mb: float = Field(200.0, ge=0, description="free disk below which /api/health says degraded")
    max_header_bytes: int = Field(65_536, ge=4_096, le=16_777_216, description="largest request head (headers)")
    max_connections: int = Field(256, ge=8, le=100_000, description="concurrent connections (503 beyond)")

    @field_validator("dask")
    @classmethod
    def _dask_address(cls, value: str | None) -> str | None:
        if value is not None and "://" not in value:
            raise ValueError(f"needs a scheduler address like tcp://host:8786, not {value!r}")
        return value

    @field_validator("scene_host")
    @classmethod
    def _scene_on_loopback(cls, value: str) -> str:
        if value not in LOOPBACK:  # viser has no authentication of its own
            raise ValueError(f"the 3-D scene has no token check and serves loopback only, not {value!r} "
                             "(reach it through an SSH tunnel)")
        return value

    @model_validator(mode="after")
    def _token_from_file(self) -> "Settings":
        if self.token_file is not None and self.token is None:
            try:
                text = self.token_file.read_text().strip().splitlines()
            except (OSError, UnicodeDecodeError) as exc:
                raise ValueError(f"cannot read the token file {self.token_file}: {exc}") from None
            if not text or not text[0].strip():
                raise ValueError(f"the token file {self.token_file} is empty")
            object.__setattr__(self, "token", SecretStr(text[0].strip()))
        return self

    def analysis_max_bytes(self) -> int | None:
        return None if self.max_analysis_gb is None else int(self.max_analysis_gb * 2**30)

    def retention(self) -> Retention:
        return Retention(self.keep_runs, self.keep_days)

    def store_max_bytes(self) -> int | None:
        return None if self.max_store_mb is None else int(self.max_store_mb * 1e6)

    def token_value(self) -> str | None:
        return self.token.get_secret_value() if self.token is not None else None


def load_settings(**given) -> Settings:
    """Settings from what the command line gave (None: not given), then ``FRI_*``, then defaults.
    A bad value is one :class:`UserError` naming the setting and what is allowed."""
    try:
        return Settings(**{k: v for k, v in given.items() if v is not None})
    except ValidationError as exc:
        err = exc.errors()[0]
        name = ".".join(str(p) for p in err.get("loc", ())) or "settings"
        msg = str(err.get("msg", "invalid")).removeprefix("Value error, ")
        raise UserError(f"{name.replace('_', '-')}: {msg}") from None
