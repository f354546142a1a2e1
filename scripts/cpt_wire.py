"""The cpt wire messages as ctypes structures, for PyPI's iceoryx2==0.10.0.

GENERATED from the Rust wire types (protocol/src/wire.rs, protocol/src/sample.rs)
by `cpt python-types --out scripts/cpt_wire.py`: do not edit; regenerate after a wire type changes
(tests/outside.rs fails while this file differs from the command's output).

Each class is the #[repr(C)] Rust struct of the same name, field for field;
`type_name()` returns its versioned iceoryx2 type name (iceoryx2 refuses a
payload whose name, size or alignment differ). `SERVICES` maps each service
name to the message class it carries:

    import iceoryx2 as iox
    import cpt_wire
    service = (node.service_builder(iox.ServiceName.new("cpt/status"))
               .publish_subscribe(cpt_wire.SERVICES["cpt/status"]).open())

`to_dict(msg)` turns a message into plain Python values (arrays as lists).
"""

import ctypes

# Declaration list entries in StatusMsg.list_head.
STATUS_LIST_HEAD = 3
# Entries of StatusMsg's decl_* arrays and of Truth.source_xy_m.
MAX_SOURCES = 4
# Most cells of the compact map grid along x.
MAP_GRID_MAX_X = 128
# Most cells of the compact map grid along y.
MAP_GRID_MAX_Y = 64
# Cells of MapGridMsg's arrays (nx * ny of them are meaningful).
MAP_GRID_CELLS = 8192
# Bytes of AbortMsg.reset_reason (UTF-8, NUL-padded).
RESET_REASON_BYTES = 64
# Byte streams counted in SimClock.bytes_written.
SIM_STREAMS = 3

# LoopStatsMsg.process: code -> name.
PROCESS = {
    0: "cpt-sim",
    1: "cpt-sensors",
    2: "cpt-executive",
    3: "cpt-watchdog",
    4: "cpt-frontseat",
}

# StatusMsg.behavior: code -> name.
BEHAVIOR = {
    0: "goto_start",
    1: "find_plume",
    2: "track_in",
    3: "track_out",
    4: "reacquire",
    5: "flyby",
    6: "goto_home",
    7: "complete",
    8: "aborted",
}

# AbortMsg.cause: code -> name (0: nothing latched).
ABORT_CAUSE = {
    1: "cage",
    2: "nav_stale",
    3: "executive_silent",
    4: "peer_dead",
    5: "samples_stale",
    6: "deadline_misses",
    7: "latch_unreadable",
    8: "instrument_stale",
}

# AbortMsg.latch_record: code -> name.
LATCH_RECORD = {
    0: "ok",
    1: "pending",
    2: "missing",
    3: "not_private",
    4: "unreadable",
    5: "unwritable",
    6: "disagrees",
}

# AbortMsg.verdict: code -> name.
VERDICT = {
    0: "healthy",
    1: "degraded",
    2: "abort",
}


class Header(ctypes.Structure):
    """`cpt::Header.v1` (32 bytes, alignment 8)."""

    _fields_ = [
        ("seq", ctypes.c_uint64),
        ("stamp_ns", ctypes.c_uint64),
        ("t_ns", ctypes.c_uint64),
        ("epoch", ctypes.c_uint64),
    ]
    # Rust's layout: (field, offset, size, Rust type).
    RUST_LAYOUT = (
        ("seq", 0, 8, "u64"),
        ("stamp_ns", 8, 8, "u64"),
        ("t_ns", 16, 8, "u64"),
        ("epoch", 24, 8, "u64"),
    )
    RUST_SIZE = 32
    RUST_ALIGN = 8

    @staticmethod
    def type_name() -> str:
        return "cpt::Header.v1"


class RawNav(ctypes.Structure):
    """`cpt::RawNav.v2` (32 bytes, alignment 8)."""

    _fields_ = [
        ("t_ns", ctypes.c_uint64),
        ("x_m", ctypes.c_double),
        ("y_m", ctypes.c_double),
        ("altitude_m", ctypes.c_double),
    ]
    # Rust's layout: (field, offset, size, Rust type).
    RUST_LAYOUT = (
        ("t_ns", 0, 8, "u64"),
        ("x_m", 8, 8, "f64"),
        ("y_m", 16, 8, "f64"),
        ("altitude_m", 24, 8, "f64"),
    )
    RUST_SIZE = 32
    RUST_ALIGN = 8

    @staticmethod
    def type_name() -> str:
        return "cpt::RawNav.v2"


class NavMsg(ctypes.Structure):
    """`cpt::NavMsg.v2` (64 bytes, alignment 8)."""

    _fields_ = [
        ("header", Header),
        ("reading", RawNav),
    ]
    # Rust's layout: (field, offset, size, Rust type).
    RUST_LAYOUT = (
        ("header", 0, 32, "Header"),
        ("reading", 32, 32, "RawNav"),
    )
    RUST_SIZE = 64
    RUST_ALIGN = 8

    @staticmethod
    def type_name() -> str:
        return "cpt::NavMsg.v2"


class RawHeading(ctypes.Structure):
    """`cpt::RawHeading.v1` (16 bytes, alignment 8)."""

    _fields_ = [
        ("t_ns", ctypes.c_uint64),
        ("heading_deg", ctypes.c_double),
    ]
    # Rust's layout: (field, offset, size, Rust type).
    RUST_LAYOUT = (
        ("t_ns", 0, 8, "u64"),
        ("heading_deg", 8, 8, "f64"),
    )
    RUST_SIZE = 16
    RUST_ALIGN = 8

    @staticmethod
    def type_name() -> str:
        return "cpt::RawHeading.v1"


class HeadingMsg(ctypes.Structure):
    """`cpt::HeadingMsg.v1` (48 bytes, alignment 8)."""

    _fields_ = [
        ("header", Header),
        ("reading", RawHeading),
    ]
    # Rust's layout: (field, offset, size, Rust type).
    RUST_LAYOUT = (
        ("header", 0, 32, "Header"),
        ("reading", 32, 16, "RawHeading"),
    )
    RUST_SIZE = 48
    RUST_ALIGN = 8

    @staticmethod
    def type_name() -> str:
        return "cpt::HeadingMsg.v1"


class RawFluorometer(ctypes.Structure):
    """`cpt::RawFluorometer.v1` (16 bytes, alignment 8)."""

    _fields_ = [
        ("t_ns", ctypes.c_uint64),
        ("concentration", ctypes.c_double),
    ]
    # Rust's layout: (field, offset, size, Rust type).
    RUST_LAYOUT = (
        ("t_ns", 0, 8, "u64"),
        ("concentration", 8, 8, "f64"),
    )
    RUST_SIZE = 16
    RUST_ALIGN = 8

    @staticmethod
    def type_name() -> str:
        return "cpt::RawFluorometer.v1"


class FluorometerMsg(ctypes.Structure):
    """`cpt::FluorometerMsg.v1` (48 bytes, alignment 8)."""

    _fields_ = [
        ("header", Header),
        ("reading", RawFluorometer),
    ]
    # Rust's layout: (field, offset, size, Rust type).
    RUST_LAYOUT = (
        ("header", 0, 32, "Header"),
        ("reading", 32, 16, "RawFluorometer"),
    )
    RUST_SIZE = 48
    RUST_ALIGN = 8

    @staticmethod
    def type_name() -> str:
        return "cpt::FluorometerMsg.v1"


class RawFlow(ctypes.Structure):
    """`cpt::RawFlow.v1` (24 bytes, alignment 8)."""

    _fields_ = [
        ("t_ns", ctypes.c_uint64),
        ("east_mps", ctypes.c_double),
        ("north_mps", ctypes.c_double),
    ]
    # Rust's layout: (field, offset, size, Rust type).
    RUST_LAYOUT = (
        ("t_ns", 0, 8, "u64"),
        ("east_mps", 8, 8, "f64"),
        ("north_mps", 16, 8, "f64"),
    )
    RUST_SIZE = 24
    RUST_ALIGN = 8

    @staticmethod
    def type_name() -> str:
        return "cpt::RawFlow.v1"


class FlowMsg(ctypes.Structure):
    """`cpt::FlowMsg.v1` (56 bytes, alignment 8)."""

    _fields_ = [
        ("header", Header),
        ("reading", RawFlow),
    ]
    # Rust's layout: (field, offset, size, Rust type).
    RUST_LAYOUT = (
        ("header", 0, 32, "Header"),
        ("reading", 32, 24, "RawFlow"),
    )
    RUST_SIZE = 56
    RUST_ALIGN = 8

    @staticmethod
    def type_name() -> str:
        return "cpt::FlowMsg.v1"


class SimClock(ctypes.Structure):
    """`cpt::SimClock.v2` (72 bytes, alignment 8)."""

    _fields_ = [
        ("header", Header),
        ("finished", ctypes.c_bool),
        ("sync_bytes", ctypes.c_bool),
        ("bytes_written", ctypes.c_uint64 * 3),
        ("nav_sentences", ctypes.c_uint64),
    ]
    # Rust's layout: (field, offset, size, Rust type).
    RUST_LAYOUT = (
        ("header", 0, 32, "Header"),
        ("finished", 32, 1, "bool"),
        ("sync_bytes", 33, 1, "bool"),
        ("bytes_written", 40, 24, "[u64; 3]"),
        ("nav_sentences", 64, 8, "u64"),
    )
    RUST_SIZE = 72
    RUST_ALIGN = 8

    @staticmethod
    def type_name() -> str:
        return "cpt::SimClock.v2"


class RelayClock(ctypes.Structure):
    """`cpt::RelayClock.v1` (32 bytes, alignment 8)."""

    _fields_ = [
        ("header", Header),
    ]
    # Rust's layout: (field, offset, size, Rust type).
    RUST_LAYOUT = (
        ("header", 0, 32, "Header"),
    )
    RUST_SIZE = 32
    RUST_ALIGN = 8

    @staticmethod
    def type_name() -> str:
        return "cpt::RelayClock.v1"


class Truth(ctypes.Structure):
    """`cpt::Truth.v2` (168 bytes, alignment 8)."""

    _fields_ = [
        ("header", Header),
        ("x_m", ctypes.c_double),
        ("y_m", ctypes.c_double),
        ("heading_deg", ctypes.c_double),
        ("speed_mps", ctypes.c_double),
        ("source_x_m", ctypes.c_double),
        ("source_y_m", ctypes.c_double),
        ("flow_e", ctypes.c_double),
        ("flow_n", ctypes.c_double),
        ("safe_action", ctypes.c_bool),
        ("n_sources", ctypes.c_uint8),
        ("source_xy_m", (ctypes.c_double * 2) * 4),
    ]
    # Rust's layout: (field, offset, size, Rust type).
    RUST_LAYOUT = (
        ("header", 0, 32, "Header"),
        ("x_m", 32, 8, "f64"),
        ("y_m", 40, 8, "f64"),
        ("heading_deg", 48, 8, "f64"),
        ("speed_mps", 56, 8, "f64"),
        ("source_x_m", 64, 8, "f64"),
        ("source_y_m", 72, 8, "f64"),
        ("flow_e", 80, 8, "f64"),
        ("flow_n", 88, 8, "f64"),
        ("safe_action", 96, 1, "bool"),
        ("n_sources", 97, 1, "u8"),
        ("source_xy_m", 104, 64, "[[f64; 2]; 4]"),
    )
    RUST_SIZE = 168
    RUST_ALIGN = 8

    @staticmethod
    def type_name() -> str:
        return "cpt::Truth.v2"


class Vector2(ctypes.Structure):
    """`cpt::Vector2.v1` (32 bytes, alignment 8)."""

    _fields_ = [
        ("x", ctypes.c_double),
        ("y", ctypes.c_double),
        ("age_ns", ctypes.c_uint64),
        ("valid", ctypes.c_bool),
    ]
    # Rust's layout: (field, offset, size, Rust type).
    RUST_LAYOUT = (
        ("x", 0, 8, "f64"),
        ("y", 8, 8, "f64"),
        ("age_ns", 16, 8, "u64"),
        ("valid", 24, 1, "bool"),
    )
    RUST_SIZE = 32
    RUST_ALIGN = 8

    @staticmethod
    def type_name() -> str:
        return "cpt::Vector2.v1"


class Scalar(ctypes.Structure):
    """`cpt::Scalar.v1` (24 bytes, alignment 8)."""

    _fields_ = [
        ("value", ctypes.c_double),
        ("age_ns", ctypes.c_uint64),
        ("valid", ctypes.c_bool),
    ]
    # Rust's layout: (field, offset, size, Rust type).
    RUST_LAYOUT = (
        ("value", 0, 8, "f64"),
        ("age_ns", 8, 8, "u64"),
        ("valid", 16, 1, "bool"),
    )
    RUST_SIZE = 24
    RUST_ALIGN = 8

    @staticmethod
    def type_name() -> str:
        return "cpt::Scalar.v1"


class SensorSample(ctypes.Structure):
    """`cpt::SensorSample.v2` (152 bytes, alignment 8)."""

    _fields_ = [
        ("seq", ctypes.c_uint64),
        ("t_ns", ctypes.c_uint64),
        ("position_m", Vector2),
        ("heading_deg", Scalar),
        ("flow_mps", Vector2),
        ("concentration", Scalar),
        ("altitude_m", Scalar),
    ]
    # Rust's layout: (field, offset, size, Rust type).
    RUST_LAYOUT = (
        ("seq", 0, 8, "u64"),
        ("t_ns", 8, 8, "u64"),
        ("position_m", 16, 32, "Vector2"),
        ("heading_deg", 48, 24, "Scalar"),
        ("flow_mps", 72, 32, "Vector2"),
        ("concentration", 104, 24, "Scalar"),
        ("altitude_m", 128, 24, "Scalar"),
    )
    RUST_SIZE = 152
    RUST_ALIGN = 8

    @staticmethod
    def type_name() -> str:
        return "cpt::SensorSample.v2"


class SampleMsg(ctypes.Structure):
    """`cpt::SampleMsg.v2` (184 bytes, alignment 8)."""

    _fields_ = [
        ("header", Header),
        ("sample", SensorSample),
    ]
    # Rust's layout: (field, offset, size, Rust type).
    RUST_LAYOUT = (
        ("header", 0, 32, "Header"),
        ("sample", 32, 152, "SensorSample"),
    )
    RUST_SIZE = 184
    RUST_ALIGN = 8

    @staticmethod
    def type_name() -> str:
        return "cpt::SampleMsg.v2"


class CommandMsg(ctypes.Structure):
    """`cpt::CommandMsg.v2` (88 bytes, alignment 8)."""

    _fields_ = [
        ("header", Header),
        ("heading_deg", ctypes.c_double),
        ("speed_mps", ctypes.c_double),
        ("altitude_m", ctypes.c_double),
        ("altitude_valid", ctypes.c_bool),
        ("sample_seq", ctypes.c_uint64),
        ("sample_stamp_ns", ctypes.c_uint64),
        ("safe", ctypes.c_bool),
    ]
    # Rust's layout: (field, offset, size, Rust type).
    RUST_LAYOUT = (
        ("header", 0, 32, "Header"),
        ("heading_deg", 32, 8, "f64"),
        ("speed_mps", 40, 8, "f64"),
        ("altitude_m", 48, 8, "f64"),
        ("altitude_valid", 56, 1, "bool"),
        ("sample_seq", 64, 8, "u64"),
        ("sample_stamp_ns", 72, 8, "u64"),
        ("safe", 80, 1, "bool"),
    )
    RUST_SIZE = 88
    RUST_ALIGN = 8

    @staticmethod
    def type_name() -> str:
        return "cpt::CommandMsg.v2"


class StatusMsg(ctypes.Structure):
    """`cpt::StatusMsg.v3` (376 bytes, alignment 8)."""

    _fields_ = [
        ("header", Header),
        ("behavior", ctypes.c_uint8),
        ("cage_active", ctypes.c_bool),
        ("outside_m", ctypes.c_double),
        ("detections", ctypes.c_uint64),
        ("declaration_points", ctypes.c_uint32),
        ("list_len", ctypes.c_uint32),
        ("list_head", (ctypes.c_double * 2) * 3),
        ("declared", ctypes.c_bool),
        ("declared_x_m", ctypes.c_double),
        ("declared_y_m", ctypes.c_double),
        ("faults", ctypes.c_uint8),
        ("track_outs", ctypes.c_uint32),
        ("reacquires", ctypes.c_uint32),
        ("find_entries", ctypes.c_uint32),
        ("cage_overrides", ctypes.c_uint32),
        ("declared_low_confidence", ctypes.c_bool),
        ("map_valid", ctypes.c_bool),
        ("map_mean_x_m", ctypes.c_double),
        ("map_mean_y_m", ctypes.c_double),
        ("map_peak_x_m", ctypes.c_double),
        ("map_peak_y_m", ctypes.c_double),
        ("map_region_m2", ctypes.c_double),
        ("map_detections", ctypes.c_uint32),
        ("n_declared", ctypes.c_uint8),
        ("decl_low_confidence", ctypes.c_bool * 4),
        ("decl_xy_m", (ctypes.c_double * 2) * 4),
        ("decl_region_m2", ctypes.c_double * 4),
        ("decl_confidence", ctypes.c_double * 4),
        ("decl_t_ns", ctypes.c_uint64 * 4),
    ]
    # Rust's layout: (field, offset, size, Rust type).
    RUST_LAYOUT = (
        ("header", 0, 32, "Header"),
        ("behavior", 32, 1, "u8"),
        ("cage_active", 33, 1, "bool"),
        ("outside_m", 40, 8, "f64"),
        ("detections", 48, 8, "u64"),
        ("declaration_points", 56, 4, "u32"),
        ("list_len", 60, 4, "u32"),
        ("list_head", 64, 48, "[[f64; 2]; 3]"),
        ("declared", 112, 1, "bool"),
        ("declared_x_m", 120, 8, "f64"),
        ("declared_y_m", 128, 8, "f64"),
        ("faults", 136, 1, "u8"),
        ("track_outs", 140, 4, "u32"),
        ("reacquires", 144, 4, "u32"),
        ("find_entries", 148, 4, "u32"),
        ("cage_overrides", 152, 4, "u32"),
        ("declared_low_confidence", 156, 1, "bool"),
        ("map_valid", 157, 1, "bool"),
        ("map_mean_x_m", 160, 8, "f64"),
        ("map_mean_y_m", 168, 8, "f64"),
        ("map_peak_x_m", 176, 8, "f64"),
        ("map_peak_y_m", 184, 8, "f64"),
        ("map_region_m2", 192, 8, "f64"),
        ("map_detections", 200, 4, "u32"),
        ("n_declared", 204, 1, "u8"),
        ("decl_low_confidence", 205, 4, "[bool; 4]"),
        ("decl_xy_m", 216, 64, "[[f64; 2]; 4]"),
        ("decl_region_m2", 280, 32, "[f64; 4]"),
        ("decl_confidence", 312, 32, "[f64; 4]"),
        ("decl_t_ns", 344, 32, "[u64; 4]"),
    )
    RUST_SIZE = 376
    RUST_ALIGN = 8

    @staticmethod
    def type_name() -> str:
        return "cpt::StatusMsg.v3"


class MapGridMsg(ctypes.Structure):
    """`cpt::MapGridMsg.v1` (16472 bytes, alignment 8)."""

    _fields_ = [
        ("header", Header),
        ("nx", ctypes.c_uint16),
        ("ny", ctypes.c_uint16),
        ("cell_m", ctypes.c_double),
        ("origin_x_m", ctypes.c_double),
        ("origin_y_m", ctypes.c_double),
        ("mean_x_m", ctypes.c_double),
        ("mean_y_m", ctypes.c_double),
        ("region_m2", ctypes.c_double),
        ("levels", ctypes.c_uint8 * 8192),
        ("region", ctypes.c_uint8 * 8192),
    ]
    # Rust's layout: (field, offset, size, Rust type).
    RUST_LAYOUT = (
        ("header", 0, 32, "Header"),
        ("nx", 32, 2, "u16"),
        ("ny", 34, 2, "u16"),
        ("cell_m", 40, 8, "f64"),
        ("origin_x_m", 48, 8, "f64"),
        ("origin_y_m", 56, 8, "f64"),
        ("mean_x_m", 64, 8, "f64"),
        ("mean_y_m", 72, 8, "f64"),
        ("region_m2", 80, 8, "f64"),
        ("levels", 88, 8192, "[u8; 8192]"),
        ("region", 8280, 8192, "[u8; 8192]"),
    )
    RUST_SIZE = 16472
    RUST_ALIGN = 8

    @staticmethod
    def type_name() -> str:
        return "cpt::MapGridMsg.v1"


class AbortMsg(ctypes.Structure):
    """`cpt::AbortMsg.v3` (120 bytes, alignment 8)."""

    _fields_ = [
        ("header", Header),
        ("latched", ctypes.c_bool),
        ("cause", ctypes.c_uint8),
        ("verdict", ctypes.c_uint8),
        ("latch_record", ctypes.c_uint8),
        ("outside_m", ctypes.c_double),
        ("resets", ctypes.c_uint32),
        ("latch_faults", ctypes.c_uint32),
        ("reset_reason", ctypes.c_uint8 * 64),
    ]
    # Rust's layout: (field, offset, size, Rust type).
    RUST_LAYOUT = (
        ("header", 0, 32, "Header"),
        ("latched", 32, 1, "bool"),
        ("cause", 33, 1, "u8"),
        ("verdict", 34, 1, "u8"),
        ("latch_record", 35, 1, "u8"),
        ("outside_m", 40, 8, "f64"),
        ("resets", 48, 4, "u32"),
        ("latch_faults", 52, 4, "u32"),
        ("reset_reason", 56, 64, "[u8; 64]"),
    )
    RUST_SIZE = 120
    RUST_ALIGN = 8

    @staticmethod
    def type_name() -> str:
        return "cpt::AbortMsg.v3"


class LoopWindow(ctypes.Structure):
    """`cpt::LoopWindow.v1` (80 bytes, alignment 8)."""

    _fields_ = [
        ("cycles", ctypes.c_uint64),
        ("late_p50_ns", ctypes.c_uint64),
        ("late_p99_ns", ctypes.c_uint64),
        ("late_p999_ns", ctypes.c_uint64),
        ("late_max_ns", ctypes.c_uint64),
        ("compute_p50_ns", ctypes.c_uint64),
        ("compute_p99_ns", ctypes.c_uint64),
        ("compute_max_ns", ctypes.c_uint64),
        ("misses", ctypes.c_uint64),
        ("skips", ctypes.c_uint64),
    ]
    # Rust's layout: (field, offset, size, Rust type).
    RUST_LAYOUT = (
        ("cycles", 0, 8, "u64"),
        ("late_p50_ns", 8, 8, "u64"),
        ("late_p99_ns", 16, 8, "u64"),
        ("late_p999_ns", 24, 8, "u64"),
        ("late_max_ns", 32, 8, "u64"),
        ("compute_p50_ns", 40, 8, "u64"),
        ("compute_p99_ns", 48, 8, "u64"),
        ("compute_max_ns", 56, 8, "u64"),
        ("misses", 64, 8, "u64"),
        ("skips", 72, 8, "u64"),
    )
    RUST_SIZE = 80
    RUST_ALIGN = 8

    @staticmethod
    def type_name() -> str:
        return "cpt::LoopWindow.v1"


class LoopStatsMsg(ctypes.Structure):
    """`cpt::LoopStatsMsg.v1` (272 bytes, alignment 8)."""

    _fields_ = [
        ("header", Header),
        ("process", ctypes.c_uint8),
        ("period_ns", ctypes.c_uint64),
        ("window", LoopWindow),
        ("total", LoopWindow),
        ("reaction_ns", ctypes.c_uint64 * 6),
        ("foreign_epoch", ctypes.c_uint64),
        ("seq_gaps", ctypes.c_uint64),
    ]
    # Rust's layout: (field, offset, size, Rust type).
    RUST_LAYOUT = (
        ("header", 0, 32, "Header"),
        ("process", 32, 1, "u8"),
        ("period_ns", 40, 8, "u64"),
        ("window", 48, 80, "LoopWindow"),
        ("total", 128, 80, "LoopWindow"),
        ("reaction_ns", 208, 48, "[u64; 6]"),
        ("foreign_epoch", 256, 8, "u64"),
        ("seq_gaps", 264, 8, "u64"),
    )
    RUST_SIZE = 272
    RUST_ALIGN = 8

    @staticmethod
    def type_name() -> str:
        return "cpt::LoopStatsMsg.v1"


# Every service of the stack: name -> message class.
SERVICES = {
    "cpt/raw/nav": NavMsg,
    "cpt/raw/heading": HeadingMsg,
    "cpt/raw/fluorometer": FluorometerMsg,
    "cpt/raw/flow": FlowMsg,
    "cpt/sim/clock": SimClock,
    "cpt/frontseat/clock": RelayClock,
    "cpt/sim/truth": Truth,
    "cpt/sample": SampleMsg,
    "cpt/command": CommandMsg,
    "cpt/status": StatusMsg,
    "cpt/map": MapGridMsg,
    "cpt/abort": AbortMsg,
    "cpt/loopstats": LoopStatsMsg,
}

# Every message class, nested ones first.
MESSAGES = (Header, RawNav, NavMsg, RawHeading, HeadingMsg, RawFluorometer, FluorometerMsg, RawFlow, FlowMsg, SimClock, RelayClock, Truth, Vector2, Scalar, SensorSample, SampleMsg, CommandMsg, StatusMsg, MapGridMsg, AbortMsg, LoopWindow, LoopStatsMsg,)


def _plain(v):
    if isinstance(v, ctypes.Structure):
        return to_dict(v)
    if isinstance(v, ctypes.Array):
        return [_plain(x) for x in v]
    return v


def to_dict(msg) -> dict:
    """A message's fields as plain Python values (nested structs as dicts,
    arrays as lists)."""
    return {name: _plain(getattr(msg, name)) for name, _ in msg._fields_}


def layout_errors() -> list:
    """Where ctypes lays a class out differently from Rust (empty: nowhere)."""
    errors = []
    for cls in MESSAGES:
        if ctypes.sizeof(cls) != cls.RUST_SIZE or ctypes.alignment(cls) != cls.RUST_ALIGN:
            errors.append(
                f"{cls.__name__}: ctypes size {ctypes.sizeof(cls)} align {ctypes.alignment(cls)}, "
                f"Rust size {cls.RUST_SIZE} align {cls.RUST_ALIGN}"
            )
        names = [name for name, _ in cls._fields_]
        if names != [f[0] for f in cls.RUST_LAYOUT]:
            errors.append(f"{cls.__name__}: fields {names}, Rust {[f[0] for f in cls.RUST_LAYOUT]}")
            continue
        for name, offset, size, _ in cls.RUST_LAYOUT:
            d = getattr(cls, name)
            if (d.offset, d.size) != (offset, size):
                errors.append(
                    f"{cls.__name__}.{name}: ctypes offset {d.offset} size {d.size}, Rust offset {offset} size {size}"
                )
    return errors


def ctypes_layout() -> dict:
    """The layout ctypes computed for each class (what `python3 cpt_wire.py`
    prints as JSON; tests/outside.rs compares it with the Rust types)."""
    return {
        cls.__name__: {
            "type_name": cls.type_name(),
            "size": ctypes.sizeof(cls),
            "align": ctypes.alignment(cls),
            "fields": [[name, getattr(cls, name).offset, getattr(cls, name).size] for name, _ in cls._fields_],
        }
        for cls in MESSAGES
    }


_errors = layout_errors()
if _errors:
    raise ImportError("cpt_wire: ctypes disagrees with the Rust layout: " + "; ".join(_errors))

if __name__ == "__main__":
    import json

    print(json.dumps({"messages": ctypes_layout(), "services": {k: v.__name__ for k, v in SERVICES.items()}}))
