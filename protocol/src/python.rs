//! `cpt python-types`: the Python module of the wire messages
//! (`scripts/cpt_wire.py`), generated from the Rust layout tables
//! ([`crate::layout`]), never written by hand.
//!
//! The module holds a `ctypes.Structure` per wire struct (nested ones
//! first) with the Rust type's iceoryx2 `type_name()`, the service table
//! (`SERVICES`: name to message class), the array constants and the code
//! tables. It carries Rust's offsets and sizes too and checks at import
//! that ctypes computed the same, so a Python whose ctypes lays a struct
//! out differently fails loudly instead of reading shifted fields.
//! The output depends on nothing but the Rust types: the same binary
//! writes the same bytes.

use std::fmt::Write as _;

use crate::codes::{AbortCode, Behavior, LatchRecord, Process, VerdictCode};
use crate::layout::{Elem, Field, Layout, Prim};
use crate::wire::{
    services, MAP_GRID_CELLS, MAP_GRID_MAX_X, MAP_GRID_MAX_Y, RESET_REASON_BYTES, SIM_STREAMS,
    STATUS_LIST_HEAD,
};

/// The command that writes the committed module (named in its header and
/// in the test that compares the two).
pub const REGENERATE: &str = "cpt python-types --out scripts/cpt_wire.py";

fn ctype(p: Prim) -> &'static str {
    match p {
        Prim::U8 => "ctypes.c_uint8",
        Prim::U16 => "ctypes.c_uint16",
        Prim::U32 => "ctypes.c_uint32",
        Prim::U64 => "ctypes.c_uint64",
        Prim::F64 => "ctypes.c_double",
        Prim::Bool => "ctypes.c_bool",
    }
}

/// The ctypes expression of a field's type: `(ctypes.c_double * 2) * 3`
/// for `[[f64; 2]; 3]`.
fn field_type(f: &Field) -> String {
    let mut t = match f.elem {
        Elem::Prim(p) => ctype(p).to_string(),
        Elem::Struct(l) => l.name.to_string(),
    };
    for (i, n) in f.dims.as_slice().iter().rev().enumerate() {
        t = if i == 0 {
            format!("{t} * {n}")
        } else {
            format!("({t}) * {n}")
        };
    }
    t
}

fn rust_type(f: &Field) -> String {
    let mut t = match f.elem {
        Elem::Prim(p) => p.name().to_string(),
        Elem::Struct(l) => l.name.to_string(),
    };
    for n in f.dims.as_slice().iter().rev() {
        t = format!("[{t}; {n}]");
    }
    t
}

fn code_table<T: Copy>(
    o: &mut String,
    name: &str,
    doc: &str,
    all: &[T],
    code: impl Fn(T) -> (u8, &'static str),
) {
    let _ = writeln!(o, "# {doc}");
    let _ = writeln!(o, "{name} = {{");
    for v in all {
        let (c, n) = code(*v);
        let _ = writeln!(o, "    {c}: {n:?},");
    }
    let _ = writeln!(o, "}}\n");
}

/// Every wire struct the services carry, nested ones first, each once.
pub fn layouts() -> Vec<&'static Layout> {
    let mut out = Vec::new();
    for (_, l) in services::PAYLOADS {
        l.with_nested(&mut out);
    }
    out
}

/// The Python module's text.
pub fn module() -> String {
    let mut o = String::new();
    let _ = write!(
        o,
        r#""""The cpt wire messages as ctypes structures, for PyPI's iceoryx2==0.10.0.

GENERATED from the Rust wire types (protocol/src/wire.rs, protocol/src/sample.rs)
by `{REGENERATE}`: do not edit; regenerate after a wire type changes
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

"#
    );
    for (name, v, doc) in [
        (
            "STATUS_LIST_HEAD",
            STATUS_LIST_HEAD,
            "Declaration list entries in StatusMsg.list_head.",
        ),
        (
            "MAX_SOURCES",
            crate::MAX_SOURCES,
            "Entries of StatusMsg's decl_* arrays and of Truth.source_xy_m.",
        ),
        (
            "MAP_GRID_MAX_X",
            MAP_GRID_MAX_X,
            "Most cells of the compact map grid along x.",
        ),
        (
            "MAP_GRID_MAX_Y",
            MAP_GRID_MAX_Y,
            "Most cells of the compact map grid along y.",
        ),
        (
            "MAP_GRID_CELLS",
            MAP_GRID_CELLS,
            "Cells of MapGridMsg's arrays (nx * ny of them are meaningful).",
        ),
        (
            "RESET_REASON_BYTES",
            RESET_REASON_BYTES,
            "Bytes of AbortMsg.reset_reason (UTF-8, NUL-padded).",
        ),
        (
            "SIM_STREAMS",
            SIM_STREAMS,
            "Byte streams counted in SimClock.bytes_written.",
        ),
    ] {
        let _ = writeln!(o, "# {doc}\n{name} = {v}");
    }
    o.push('\n');
    code_table(
        &mut o,
        "PROCESS",
        "LoopStatsMsg.process: code -> name.",
        &Process::ALL,
        |v| (v as u8, v.name()),
    );
    code_table(
        &mut o,
        "BEHAVIOR",
        "StatusMsg.behavior: code -> name.",
        &Behavior::ALL,
        |v| (v as u8, v.name()),
    );
    code_table(
        &mut o,
        "ABORT_CAUSE",
        "AbortMsg.cause: code -> name (0: nothing latched).",
        &AbortCode::ALL,
        |v| (v as u8, v.name()),
    );
    code_table(
        &mut o,
        "LATCH_RECORD",
        "AbortMsg.latch_record: code -> name.",
        &LatchRecord::ALL,
        |v| (v as u8, v.name()),
    );
    code_table(
        &mut o,
        "VERDICT",
        "AbortMsg.verdict: code -> name.",
        &VerdictCode::ALL,
        |v| (v as u8, v.name()),
    );

    for l in layouts() {
        let _ = writeln!(o, "\nclass {}(ctypes.Structure):", l.name);
        let _ = writeln!(
            o,
            "    \"\"\"`{}` ({} bytes, alignment {}).\"\"\"\n",
            (l.type_name)(),
            l.size,
            l.align
        );
        let _ = writeln!(o, "    _fields_ = [");
        for f in l.fields {
            let _ = writeln!(o, "        ({:?}, {}),", f.name, field_type(f));
        }
        let _ = writeln!(o, "    ]");
        let _ = writeln!(o, "    # Rust's layout: (field, offset, size, Rust type).");
        let _ = writeln!(o, "    RUST_LAYOUT = (");
        for f in l.fields {
            let _ = writeln!(
                o,
                "        ({:?}, {}, {}, {:?}),",
                f.name,
                f.offset,
                f.size,
                rust_type(f)
            );
        }
        let _ = writeln!(o, "    )");
        let _ = writeln!(o, "    RUST_SIZE = {}", l.size);
        let _ = writeln!(o, "    RUST_ALIGN = {}\n", l.align);
        let _ = writeln!(o, "    @staticmethod");
        let _ = writeln!(o, "    def type_name() -> str:");
        let _ = writeln!(o, "        return {:?}\n", (l.type_name)());
    }

    let _ = writeln!(o, "\n# Every service of the stack: name -> message class.");
    let _ = writeln!(o, "SERVICES = {{");
    for (s, l) in services::PAYLOADS {
        let _ = writeln!(o, "    {:?}: {},", s.name, l.name);
    }
    let _ = writeln!(o, "}}\n");
    let _ = writeln!(o, "# Every message class, nested ones first.");
    let names: Vec<&str> = layouts().iter().map(|l| l.name).collect();
    let _ = writeln!(o, "MESSAGES = ({},)\n", names.join(", "));
    o.push_str(
        r#"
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
"#,
    );
    o
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn array_fields_nest_outermost_last_in_ctypes() {
        let l = &<crate::wire::StatusMsg as crate::layout::WireLayout>::LAYOUT;
        let f = l.fields.iter().find(|f| f.name == "list_head").unwrap();
        assert_eq!(field_type(f), "(ctypes.c_double * 2) * 3");
        assert_eq!(rust_type(f), "[[f64; 2]; 3]");
    }

    #[test]
    fn the_module_names_every_service_and_every_nested_struct_before_its_use() {
        let m = module();
        for s in services::ALL {
            assert!(m.contains(&format!("    {:?}: ", s.name)), "{}", s.name);
        }
        let at = |n: &str| {
            m.find(&format!("class {n}("))
                .unwrap_or_else(|| panic!("{n}"))
        };
        assert!(at("Header") < at("SampleMsg"));
        assert!(at("Scalar") < at("SensorSample"));
        assert!(at("SensorSample") < at("SampleMsg"));
        assert!(at("LoopWindow") < at("LoopStatsMsg"));
        assert_eq!(m, module(), "deterministic");
    }
}
