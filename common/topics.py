"""The one registry of topics (openpilot ``cereal/services.py`` habit).

Each ``Topic`` names a key-expression pattern namespaced by fleet and robot id
(``copa/<fleet>/ugv/<id>/motion``), the message type on it, its expected rate, whether its
payload is bulk (JSON header + raw bytes) and its QoS. This module does not import Zenoh; the
transport maps ``QoS`` onto Zenoh's priority / congestion control / express.

QoS rules, checked when this module is imported (``check_registry``):

- control data (priority ``real_time`` or ``interactive_high``) uses congestion control ``drop``
  and ``express``: a stale control sample is worthless, and a control publisher must never block
  behind a slow link (no ``block`` at control priority, ever);
- only bulk or logging topics at ``data_low``/``background`` priority may use ``block``.

Liveliness: each agent declares a token at ``liveliness_key(fleet, role, robot_id)``
(``copa/<fleet>/alive/<role>/<id>``); it vanishes when the agent's session ends or dies.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Literal

from common.messages import (
    AgentStatus,
    CameraFrameHeader,
    GimbalState,
    Message,
    MPCPlan,
    SimUAVTruth,
    SimUGVTruth,
    UAVCommand,
    UAVStateEstimate,
    UAVTelemetry,
    UGVMotionEstimate,
    UGVMotionForecast,
    WheelEncoderTicks,
)

Priority = Literal["real_time", "interactive_high", "interactive_low", "data_high", "data", "data_low", "background"]
CONTROL_PRIORITIES: frozenset[str] = frozenset({"real_time", "interactive_high"})
BLOCK_ALLOWED_PRIORITIES: frozenset[str] = frozenset({"data_low", "background"})

ROOT = "copa"
_ID_RE = re.compile(r"^[A-Za-z0-9_\-]+$")


@dataclass(frozen=True)
class QoS:
    """Zenoh publication QoS: priority, congestion control ('drop' | 'block'), express (no batching)."""

    priority: Priority = "data"
    congestion: Literal["drop", "block"] = "drop"
    express: bool = False


CONTROL_QOS = QoS(priority="real_time", congestion="drop", express=True)
COMMAND_QOS = QoS(priority="interactive_high", congestion="drop", express=True)
"""For operator commands: ahead of data, never blocking; the sender repeats until acknowledged."""
"""For data a controller consumes each cycle: newest wins, never queued, never blocking."""
TELEMETRY_QOS = QoS(priority="data_high", congestion="drop", express=True)
DATA_QOS = QoS(priority="data", congestion="drop", express=False)
STATUS_QOS = QoS(priority="data_low", congestion="drop", express=False)


def check_id(value: str, what: str = "id") -> str:
    """A fleet or robot id is one key-expression chunk: letters, digits, '_' and '-'."""
    if not isinstance(value, str) or not _ID_RE.match(value):
        raise ValueError(f"{what} {value!r} must match {_ID_RE.pattern} (one key-expression chunk)")
    return value


@dataclass(frozen=True)
class Topic:
    """One stream on the wire.

    pattern: key expression with ``{fleet}`` and ``{robot}`` placeholders; msg_type: the
    ``common.messages`` class on it; rate_hz: expected publication rate (Hz; 0 = irregular);
    bulk: payload is ``encode_bulk(header, data)``; qos: publication QoS.
    """

    name: str
    pattern: str
    msg_type: type[Message]
    rate_hz: float
    qos: QoS = field(default_factory=QoS)
    bulk: bool = False
    description: str = ""

    def key(self, fleet: str, robot: str) -> str:
        """The concrete key expression for one robot of one fleet."""
        return self.pattern.format(fleet=check_id(fleet, "fleet"), robot=check_id(robot, "robot id"))

    def key_any_robot(self, fleet: str) -> str:
        """Key expression matching this topic for every robot of a fleet."""
        return self.pattern.format(fleet=check_id(fleet, "fleet"), robot="*")

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz if self.rate_hz > 0 else float("inf")


def liveliness_key(fleet: str, role: str, robot: str) -> str:
    """Liveliness token key of an agent: ``copa/<fleet>/alive/<role>/<robot>`` ('*' allowed)."""
    parts = [check_id(fleet, "fleet")]
    for value, what in ((role, "role"), (robot, "robot id")):
        parts.append(value if value in ("*", "**") else check_id(value, what))
    return f"{ROOT}/{parts[0]}/alive/{parts[1]}/{parts[2]}"


_TOPIC_LIST: tuple[Topic, ...] = (
    # UGV agent
    Topic("ugv_motion", ROOT + "/{fleet}/ugv/{robot}/motion", UGVMotionEstimate, 50.0, CONTROL_QOS,
          description="v_x, a_x, omega_z from wheel odometry (ugv_agent)"),
    Topic("ugv_encoders", ROOT + "/{fleet}/ugv/{robot}/encoders", WheelEncoderTicks, 50.0, CONTROL_QOS,
          description="cumulative wheel-encoder ticks (simulated UGV, or a remote encoder board)"),
    Topic("ugv_status", ROOT + "/{fleet}/ugv/{robot}/status", AgentStatus, 1.0, STATUS_QOS,
          description="UGV agent health counters"),
    # simulator only
    Topic("sim_uav_truth", ROOT + "/{fleet}/sim/uav/{robot}/truth", SimUAVTruth, 50.0, DATA_QOS,
          description="simulated UAV truth (absolute and relative to the UGV), for scoring; never consumed by agents"),
    Topic("sim_ugv_truth", ROOT + "/{fleet}/sim/ugv/{robot}/truth", SimUGVTruth, 50.0, DATA_QOS,
          description="simulated UGV truth, for tests and plots; never consumed by agents"),
    # UAV agent
    Topic("uav_camera", ROOT + "/{fleet}/uav/{robot}/camera", CameraFrameHeader, 30.0, DATA_QOS, bulk=True,
          description="camera frames: JSON header + raw pixels"),
    Topic("uav_gimbal", ROOT + "/{fleet}/uav/{robot}/gimbal", GimbalState, 100.0, CONTROL_QOS,
          description="gimbal angle and rate"),
    Topic("uav_telemetry", ROOT + "/{fleet}/uav/{robot}/telemetry", UAVTelemetry, 100.0, TELEMETRY_QOS,
          description="autopilot attitude, rates, thrust, state"),
    Topic("uav_estimate", ROOT + "/{fleet}/uav/{robot}/estimate", UAVStateEstimate, 50.0, TELEMETRY_QOS,
          description="the UAV agent's relative state, reference and mode"),
    Topic("uav_plan", ROOT + "/{fleet}/uav/{robot}/plan", MPCPlan, 10.0, DATA_QOS,
          description="the MPC's planned relative trajectory and gimbal angles"),
    Topic("uav_forecast", ROOT + "/{fleet}/uav/{robot}/forecast", UGVMotionForecast, 50.0, TELEMETRY_QOS,
          description="predicted UGV motion over the MPC horizon"),
    Topic("uav_status", ROOT + "/{fleet}/uav/{robot}/status", AgentStatus, 1.0, STATUS_QOS,
          description="UAV agent health counters"),
    Topic("uav_command", ROOT + "/{fleet}/uav/{robot}/cmd", UAVCommand, 0.0, COMMAND_QOS,
          description="operator commands to the UAV agent (copa uav land); only the UAV's identity may publish"),
)

TOPICS: dict[str, Topic] = {t.name: t for t in _TOPIC_LIST}
"""Every topic by name."""


def topic(name: str) -> Topic:
    """The registered topic called ``name`` (KeyError lists the known names)."""
    try:
        return TOPICS[name]
    except KeyError:
        raise KeyError(f"unknown topic {name!r}; known: {', '.join(sorted(TOPICS))}") from None


def check_registry(topics: tuple[Topic, ...] | list[Topic] = _TOPIC_LIST) -> None:
    """Raise ValueError if a topic breaks the QoS rules of the module docstring or names clash."""
    names, patterns = set(), set()
    for t in topics:
        if t.name in names or t.pattern in patterns:
            raise ValueError(f"topic {t.name!r}: duplicate name or pattern {t.pattern!r}")
        names.add(t.name)
        patterns.add(t.pattern)
        if "{fleet}" not in t.pattern or "{robot}" not in t.pattern or not t.pattern.startswith(ROOT + "/"):
            raise ValueError(f"topic {t.name!r}: pattern must start with {ROOT}/ and hold {{fleet}} and {{robot}}")
        if t.rate_hz < 0:
            raise ValueError(f"topic {t.name!r}: negative rate")
        if t.qos.priority in CONTROL_PRIORITIES and (t.qos.congestion != "drop" or not t.qos.express):
            raise ValueError(f"topic {t.name!r}: control priority {t.qos.priority} needs congestion 'drop' and express")
        if t.qos.congestion == "block" and t.qos.priority not in BLOCK_ALLOWED_PRIORITIES:
            raise ValueError(f"topic {t.name!r}: congestion 'block' only at {sorted(BLOCK_ALLOWED_PRIORITIES)}")


check_registry()
