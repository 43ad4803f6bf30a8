"""All configuration in one pydantic-settings class (environment variables GANTRY_*)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Literal

from pydantic import Field, field_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from .children import StartMethod

if TYPE_CHECKING:
    from gantry_core.twin import RigConfig

    from .rig.worker import WorkerConfig


class Settings(BaseSettings):
    """Server settings; every field can be set as GANTRY_<NAME> in the environment."""

    model_config = SettingsConfigDict(env_prefix="GANTRY_", extra="ignore")

    host: str = "127.0.0.1"
    port: int = 8000
    backend: Literal["sim", "quanser"] = "sim"
    board_kind: Literal["ip02_spg", "ip02_sip"] = Field(
        "ip02_spg", description="what is mounted on this server's board: the gantry's hanging pendulum (SPG) or the "
                                "single inverted pendulum (SIP, the cart at mid-track when a session opens); every "
                                "board session is of this kind")
    data_dir: Path = Path("gantry-data")
    quanser_board: str = "q2_usb"
    quanser_board_id: str = "0"
    # "emulated": the board is the package's double of Quanser's API (backend/plants/hil_double.py), for trying
    # the hardware path (commissioning included) without a board; `--backend quanser-emulated` sets it
    quanser_sdk: Literal["installed", "emulated"] = "installed"
    # the board's wiring and scales, as commissioning finds them (its messages name these)
    quanser_motor_sign: int = 1  # 1 or -1 (checked below: a Literal would refuse the environment's "-1")
    quanser_cart_encoder_sign: int = 1
    quanser_pendulum_encoder_sign: int = 1
    quanser_k_ec: float = Field(22.75e-6, gt=0, le=1e-3, description="cart encoder, m/count")
    quanser_amplifier_gain: float = Field(1.0, ge=0.1, le=10.0)
    sample_rate_hz: float = Field(1000.0, gt=0, le=10_000)
    stream_rate_hz: float = Field(25.0, gt=0, le=200)
    v_max: float = Field(10.0, gt=0, le=10.0)
    x_max_m: float = Field(0.6, gt=0)
    track_travel_m: float = Field(0.814, gt=0)
    start_from_left_m: float = Field(0.1, ge=0)
    stop_margin_m: float = Field(0.05, ge=0)
    server_timeout_s: float = Field(1.0, gt=0, le=5.0)
    idle_timeout_s: float = Field(900.0, gt=0)
    liveness_timeout_s: float = Field(0.5, gt=0)
    shadow_trip: bool = False  # a shadow-twin residual beyond its bounds trips the rig (not only an event)
    # the instructor's key (a Bearer for every instructor action); unset: made at the first start, printed once
    instructor_key: str | None = Field(None, min_length=16, max_length=512)
    rig_id: str = Field("board", pattern=r"^[A-Za-z0-9_-]{1,40}$", description="the board's id in /api/rigs")
    rig_name: str = Field("", max_length=80, description="the board's name for people (default: its board type)")
    slot_s: float = Field(1200.0, ge=1, le=4 * 3600, description="a queued student's turn on the board")
    turn_timeout_s: float = Field(60.0, ge=1, le=3600, description="a called student who does not show up loses the turn")
    turn_grace_s: float = Field(60.0, ge=1, le=3600, description="a holder gone this long (no operator connection, no "
                                "heartbeat) loses the turn; back within it (a reload, a new tab), they keep it")
    max_sessions: int = Field(8, ge=1)
    max_sessions_per_client: int = Field(4, ge=1)
    recording_default_s: float = Field(30.0, gt=0)
    storage_buffer_chunks: int = Field(2000, ge=10, description="samples waiting for the disk (40 per chunk at 1 kHz)")
    # the twin's physics may differ from the model that its envelope predicts with, as a real rig does
    # (e.g. '{"B_eq": 2.0}' for a worn rig): the envelope must still stop the cart in time
    twin_overrides: dict[str, float] = Field(default_factory=dict)
    # the twin's clock against the wall's: 10 runs a 4-minute Bode sweep in 24 s (a student at home, the tests)
    twin_speed: float = Field(1.0, ge=1.0, le=20.0)
    # a twin's rig process ahead of everything else on the machine as a board's is ("rig": nice -10), or at the
    # machine's own priority ("normal"): a twin that falls behind the wall only streams later (its physics are
    # in its own time), and a server of many twins (a class at home) keeps the web server that streams them
    # level with them. A board's rig process is always ahead.
    twin_priority: Literal["rig", "normal"] = "rig"
    cpu_budget_steps: int = Field(30_000_000, ge=1000)
    # web hardening (see backend/web/guard.py and backend/web/serve.py)
    allowed_hosts: list[str] = Field(default_factory=list, description="extra Host names (loopback and --host always)")
    allowed_origins: list[str] = Field(default_factory=list, description="other origins whose pages may drive the rig")
    max_body_bytes: int = Field(8 * 1024 * 1024, ge=1024)
    max_inflight: int = Field(64, ge=1, description="requests in hand at once; operators' commands never count")
    max_connections: int = Field(1000, ge=16)
    header_timeout_s: float = Field(10.0, gt=0)
    # rigs on other machines and several web replicas share one Redis (gantry-lab rig / serve --broker)
    broker: str | None = Field(None, pattern=r"^rediss?://[^\s]+$", description="redis://HOST:PORT[/DB]")
    database: str | None = Field(None, pattern=r"^postgres(ql)?://[^\s]+$",
                                 description="postgresql://USER@HOST/DB: records several replicas share (default: "
                                             "SQLite in the data directory)")
    replica_id: str = Field("", pattern=r"^[A-Za-z0-9_-]{0,40}$", description="this replica's name (default: random)")
    design_workers: int = Field(1, ge=1, le=64)
    design_queue: int = Field(4, ge=0, le=1000)
    start_method: StartMethod = Field(
        "spawn", description="how the twin's rig processes and the design workers start: spawn (a fresh "
                             "interpreter each, seconds) or forkserver (forks of one parent that imported and warmed "
                             "the twin once: milliseconds each, after that parent's own warm-up)")

    @field_validator("quanser_motor_sign", "quanser_cart_encoder_sign", "quanser_pendulum_encoder_sign")
    @classmethod
    def _sign(cls, v: int) -> int:
        if v not in (1, -1):
            raise ValueError("must be 1 or -1")
        return v

    def rig(self) -> RigConfig:
        """The rig's own limits: the server's owner sets them (flags, environment), never a client."""
        from gantry_core.twin import RigConfig  # here, not at the top: `gantry-lab --help` stays light

        return RigConfig(sample_rate_hz=self.sample_rate_hz, v_max=self.v_max, x_max_m=self.x_max_m,
                         track_travel_m=self.track_travel_m, start_from_left_m=self.start_from_left_m,
                         stop_margin_m=self.stop_margin_m)

    def worker_config(self, kind: str, server_pid: int | None) -> WorkerConfig:
        """A rig process's configuration from these settings (this server's, or a rig agent's)."""
        from .rig.worker import WorkerConfig

        return WorkerConfig(kind=kind, rig=self.rig(), stream_rate_hz=self.stream_rate_hz,
                            liveness_timeout_s=self.liveness_timeout_s, server_timeout_s=self.server_timeout_s,
                            shadow_trip=self.shadow_trip, server_pid=server_pid, quanser_board=self.quanser_board,
                            quanser_board_id=self.quanser_board_id, quanser_sdk=self.quanser_sdk,
                            quanser_wiring={"motor_sign": self.quanser_motor_sign,
                                            "cart_sign": self.quanser_cart_encoder_sign,
                                            "pendulum_sign": self.quanser_pendulum_encoder_sign,
                                            "k_ec": self.quanser_k_ec, "amplifier_gain": self.quanser_amplifier_gain},
                            twin_speed=self.twin_speed if kind == "sim" else 1.0,
                            twin_ahead=self.twin_priority == "rig")

    @property
    def db_path(self) -> Path:
        return self.data_dir / "gantry.sqlite3"
