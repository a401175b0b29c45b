//! Controllers in Python (python/swarm_vehicle.py over iceoryx2's Python bindings): the
//! module's ctypes mirrors of the wire types have swarm-wire's layout and type names and
//! encode and decode radio messages bit for bit as swarm-wire does; the Python port of
//! goto-slot (python/examples/goto_slot.py, configs/controllers/python-goto-slot.toml)
//! runs as five Python vehicle processes, reproducibly, and bit for bit as the Rust
//! goto-slot; a Python controller that raises is restarted under the restart policy and
//! fails the run without one; one that cannot be built fails the run with its reason.
//!
//! They need .venv/bin/python with iceoryx2, which they set up with scripts/python-env.sh
//! when it is missing, and fail, saying so, when that cannot be done.

mod common;

use common::*;
use iceoryx2::prelude::ZeroCopySend;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use swarm_model::radio::{Payload, Phase};
use swarm_model::Vector2;
use swarm_wire::{FrameHeader, InHeader, OutHeader, WireRadio, WireRef};

/// Runs a Python snippet (in the .venv, where `swarm_vehicle` is installed); its standard
/// output as JSON.
fn python_json(code: &str, args: &[String]) -> serde_json::Value {
    let out = Command::new(python())
        .arg("-c")
        .arg(code)
        .args(args)
        .current_dir(std::env::temp_dir())
        .stdin(Stdio::null())
        .output()
        .expect("run python");
    assert!(
        out.status.success(),
        "the snippet failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("the snippet prints JSON")
}

/// Rust's layout of a wire type: its type name, size, alignment, and each field's name,
/// offset and size in declaration order, as JSON to compare with the Python mirror's.
macro_rules! layout {
    ($t:ty, [$($f:ident),* $(,)?]) => {{
        let v = <$t>::default();
        let fields: Vec<serde_json::Value> = vec![$(serde_json::json!([
            stringify!($f),
            std::mem::offset_of!($t, $f),
            std::mem::size_of_val(&v.$f)
        ])),*];
        // SAFETY: every type of the wire is mirrored with the same layout, which is what
        // this test checks.
        let name = unsafe { <$t as ZeroCopySend>::type_name() };
        serde_json::json!({
            "type_name": name,
            "size": std::mem::size_of::<$t>(),
            "align": std::mem::align_of::<$t>(),
            "fields": fields,
        })
    }};
}

#[test]
fn the_python_wire_types_have_the_rust_layout_type_names_and_constants() {
    let want = serde_json::json!({
        "types": {
            "WireRadio": layout!(WireRadio, [sender, kind, sent_s, delivered_s, data, flag, _pad]),
            "WireRef": layout!(WireRef, [frame_index, _pad, delivered_s]),
            "FrameHeader": layout!(FrameHeader, [tick, sent_mono_ns, n_messages, _pad]),
            "InHeader": layout!(InHeader, [tick, t_s, sent_mono_ns, kind, n_inbox, state]),
            "OutHeader": layout!(OutHeader, [tick, sent_mono_ns, vehicle, kind, n_outbox, flags, command, token]),
        },
        "constants": {
            "EVENT_DATA": swarm_wire::EVENT_DATA,
            "EVENT_STOP": swarm_wire::EVENT_STOP,
            "TICK_HELLO": swarm_wire::TICK_HELLO,
            "KIND_UAV": swarm_wire::KIND_UAV,
            "KIND_UGV": swarm_wire::KIND_UGV,
            "RADIO_UAV_BEACON": swarm_wire::RADIO_UAV_BEACON,
            "RADIO_UGV_STATUS": swarm_wire::RADIO_UGV_STATUS,
            "RADIO_USER": swarm_wire::RADIO_USER,
            "USER_PAYLOAD_MAX": swarm_wire::USER_PAYLOAD_MAX,
            "FRAME_BUFFER": swarm_ipc::FRAME_BUFFER,
            "OUTPUT_SERVICE": swarm_wire::OUTPUT_SERVICE,
            "OUTPUT_SHARDS": swarm_wire::OUTPUT_SHARDS,
            "output_service(3)": swarm_wire::output_service(3),
            "output_service(21)": swarm_wire::output_service(21),
            "FRAME_SERVICE": swarm_wire::FRAME_SERVICE,
            "input_service(7)": swarm_wire::input_service(7),
            "TOKEN_ENV": swarm_wire::TOKEN_ENV,
            "radio_capacity(6)": swarm_ipc::radio_capacity(6),
            "radio_capacity(257)": swarm_ipc::radio_capacity(257),
        },
    });
    // the type names are the versioned ones of the #[type_name] attributes
    for (t, name) in [
        ("WireRadio", "swarm.WireRadio.v1"),
        ("WireRef", "swarm.WireRef.v1"),
        ("FrameHeader", "swarm.FrameHeader.v1"),
        ("InHeader", "swarm.InHeader.v2"),
        ("OutHeader", "swarm.OutHeader.v2"),
    ] {
        assert_eq!(want["types"][t]["type_name"], name);
    }
    let got = python_json(
        r#"
import ctypes, json
import swarm_vehicle as sv
types = {
    t.__name__: {
        "type_name": t.type_name(),
        "size": ctypes.sizeof(t),
        "align": ctypes.alignment(t),
        "fields": [[n, getattr(t, n).offset, getattr(t, n).size] for n, _ in t._fields_],
    }
    for t in sv.WIRE_TYPES
}
names = ["EVENT_DATA", "EVENT_STOP", "TICK_HELLO", "KIND_UAV", "KIND_UGV", "RADIO_UAV_BEACON",
         "RADIO_UGV_STATUS", "RADIO_USER", "USER_PAYLOAD_MAX", "FRAME_BUFFER", "OUTPUT_SERVICE",
         "OUTPUT_SHARDS", "FRAME_SERVICE", "TOKEN_ENV"]
constants = {n: getattr(sv, n) for n in names}
constants["input_service(7)"] = sv.input_service(7)
constants["output_service(3)"] = sv.output_service(3)
constants["output_service(21)"] = sv.output_service(21)
constants["radio_capacity(6)"] = sv.radio_capacity(6)
constants["radio_capacity(257)"] = sv.radio_capacity(257)
print(json.dumps({"types": types, "constants": constants}))
"#,
        &[],
    );
    assert_eq!(got["types"], want["types"], "Python's ctypes mirrors vs swarm-wire");
    assert_eq!(got["constants"], want["constants"]);
}

/// The raw bytes of a wire message (64 bytes, no implicit padding).
fn hex(w: &WireRadio) -> String {
    // SAFETY: WireRadio is repr(C) with explicit padding fields: every byte is initialised.
    let b: [u8; std::mem::size_of::<WireRadio>()] = unsafe { std::mem::transmute(*w) };
    b.iter().map(|x| format!("{x:02x}")).collect()
}

#[test]
fn python_encodes_and_decodes_radio_messages_bit_for_bit_as_swarm_wire() {
    let mut user = [0u8; swarm_wire::USER_PAYLOAD_MAX];
    for (k, b) in user.iter_mut().enumerate() {
        *b = (k * 37 + 5) as u8;
    }
    // a word that is a NaN with a payload: carried as bits, never as a float
    user[8..16].copy_from_slice(&[0x01, 0, 0, 0, 0, 0, 0xf0, 0x7f]);
    let cases = [
        (
            0u16,
            Payload::UavBeacon {
                vl: Vector2::new(2.0, -1.5),
                on_target: true,
            },
        ),
        (
            3,
            Payload::UgvStatus {
                pos: Vector2::new(1.0e-7, -3.25),
                vel: Vector2::new(0.1, std::f64::consts::PI),
                phase: Phase::Parked,
            },
        ),
        (
            5,
            Payload::User {
                tag: 0x7e7a,
                bytes: user,
            },
        ),
    ];
    let rust: Vec<String> = cases
        .iter()
        .map(|(s, p)| hex(&swarm_wire::encode_payload(*s, 0.0, 0.0, p)))
        .collect();
    // Python decodes Rust's encodings and encodes the same payloads itself
    let got = python_json(
        r#"
import ctypes, json, sys
import swarm_vehicle as sv
decoded = []
for h in sys.argv[1:]:
    w = sv.WireRadio.from_buffer_copy(bytes.fromhex(h))
    p = sv.decode_payload(w)
    d = {"sender": w.sender, "kind": p.KIND}
    if isinstance(p, sv.User):
        d.update(tag=p.tag, data=p.data.hex())
    elif isinstance(p, sv.UgvStatus):
        d.update(x=p.x_m.hex(), y=p.y_m.hex(), vx=p.vx_mps.hex(), vy=p.vy_mps.hex(), phase=p.phase.name)
    else:
        d.update(x=p.vl_x_m.hex(), y=p.vl_y_m.hex(), on_target=p.on_target)
    decoded.append(d)
user = bytes((k * 37 + 5) % 256 for k in range(32))
user = user[:8] + bytes([1, 0, 0, 0, 0, 0, 0xF0, 0x7F]) + user[16:]
payloads = [
    (0, sv.UavBeacon(2.0, -1.5, True)),
    (3, sv.UgvStatus(1.0e-7, -3.25, 0.1, 3.141592653589793, sv.Phase.PARKED)),
    (5, sv.User(0x7E7A, user)),
]
encoded = []
for sender, p in payloads:
    w = sv.WireRadio()
    sv.encode_payload_into(w, sender, p)
    encoded.append(bytes(w).hex())
# a short user block is padded with zeros
w = sv.WireRadio()
sv.encode_payload_into(w, 2, sv.User(1, b"\x2a"))
print(json.dumps({"decoded": decoded, "encoded": encoded, "short": sv.decode_payload(w).data.hex()}))
"#,
        &rust,
    );
    assert_eq!(
        got["encoded"],
        serde_json::json!(rust),
        "Python's encoding vs swarm-wire's"
    );
    let user_hex: String = user.iter().map(|x| format!("{x:02x}")).collect();
    let h = |x: f64| python_float_hex(x);
    assert_eq!(
        got["decoded"],
        serde_json::json!([
            {"sender": 0, "kind": 1, "x": h(2.0), "y": h(-1.5), "on_target": true},
            {"sender": 3, "kind": 2, "x": h(1.0e-7), "y": h(-3.25), "vx": h(0.1), "vy": h(std::f64::consts::PI), "phase": "PARKED"},
            {"sender": 5, "kind": 3, "tag": 0x7e7a, "data": user_hex},
        ])
    );
    assert_eq!(got["short"], format!("2a{}", "00".repeat(31)));
}

/// Python's `float.hex()` of a finite, normal `x` (exact: compares the bits).
fn python_float_hex(x: f64) -> String {
    let bits = x.to_bits();
    let sign = if bits >> 63 == 1 { "-" } else { "" };
    let exp = ((bits >> 52) & 0x7ff) as i64 - 1023;
    let mantissa = bits & ((1u64 << 52) - 1);
    assert!((-1022..=1023).contains(&exp), "{x} is not normal");
    format!("{sign}0x1.{mantissa:013x}p{exp:+}")
}

/// configs/controllers/python-goto-slot.toml with `params_extra` appended to the
/// controller's params and `tail` after them, written into `dir`.
fn scenario(dir: &Path, params_extra: &str, tail: &str) -> PathBuf {
    let text = std::fs::read_to_string(repo().join("configs/controllers/python-goto-slot.toml")).unwrap();
    assert!(
        text.trim_end().ends_with("speed_mps = 0.4"),
        "the scenario must end with its controller's params"
    );
    std::fs::create_dir_all(dir).unwrap();
    let p = dir.join("python-goto-slot.toml");
    std::fs::write(&p, format!("{text}{params_extra}\n{tail}")).unwrap();
    p
}

/// `swarm run FILE -q --out DIR` from the repository root (the scenario's command and
/// script are relative paths); its output, and afterwards nothing of the run may be left
/// in shared memory.
fn run_py(file: &Path, out: &Path) -> Output {
    let _ = python();
    let child = swarm()
        .args(["run", file.to_str().unwrap(), "-q", "--out", out.to_str().unwrap()])
        .current_dir(repo())
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start swarm");
    let pid = child.id();
    let o = child.wait_with_output().expect("wait for swarm");
    let left = shm_of_supervisor(pid);
    assert!(left.is_empty(), "the run left {left:?}");
    o
}

/// The in-process run of `file` with the Rust goto-slot driving the UGVs: its digest.
fn rust_goto_slot_digest(file: &Path) -> String {
    let m = goto_slot_in_process(file);
    assert!(m.success);
    m.state_digest
}

#[test]
fn the_python_goto_slot_runs_as_processes_reproducibly_and_equals_the_rust_one() {
    let dir = out_dir("python-goto-slot");
    let file = scenario(&dir, "", "");
    let mut runs = Vec::new();
    for k in 0..2 {
        let run = dir.join(format!("run-{k}"));
        let out = run_py(&file, &run);
        let m = metrics(&run);
        assert_eq!(
            out.status.code(),
            Some(0),
            "{}\n{m}",
            String::from_utf8_lossy(&out.stderr)
        );
        assert_eq!(m["success"], true, "{m}");
        assert_eq!(m["end_reason"], "formation");
        assert_eq!(m["all_parked"], true);
        assert!(m["events"].as_array().unwrap().is_empty(), "{}", m["events"]);
        // the UGVs were Python processes, the UAV and the world swarm's; all exited 0
        let procs = processes(&run);
        assert_eq!(procs.len(), 7, "{procs:?}");
        for p in &procs {
            let name = p["name"].as_str().unwrap();
            let exe = p["executable"].as_str().unwrap();
            if name.starts_with("ugv-") {
                assert_eq!(exe, ".venv/bin/python", "{p}");
            } else {
                assert!(exe.ends_with("/swarm"), "{p}");
            }
            assert_eq!(p["exit_code"], 0, "{p}");
        }
        // user radio messages went over the air (the consensus, one per UGV per 0.1 s)
        // on top of the statuses, both counted on the UGV → UGV link
        let sent = m["links"]["ugv_to_ugv"]["sent"].as_u64().unwrap();
        let sim = m["sim_time_s"].as_f64().unwrap();
        assert!(
            sent as f64 > 2.0 * 5.0 * 4.0 * (sim - 20.0) * 10.0 * 0.9,
            "sent {sent} in {sim} s"
        );
        // mixed wake-ups: the Python UGVs on the events (an input event each per tick),
        // the built-in UAV on the futex barrier (a broadcast per tick)
        let w = &m["wakeups"];
        let ticks = m["ticks"].as_u64().unwrap();
        assert_eq!(w["barrier_ticks"].as_u64(), Some(ticks), "{w}");
        assert_eq!(w["input_events"].as_u64(), Some(5 * ticks), "{w}");
        let trajectory = std::fs::read(run.join("trajectory.csv")).unwrap();
        assert!(trajectory_rows(&run) > 1000);
        runs.push((m["state_digest"].as_str().unwrap().to_string(), trajectory));
    }
    assert_eq!(runs[0].0, runs[1].0, "two lockstep runs, two digests");
    assert!(runs[0].1 == runs[1].1, "two lockstep runs, two trajectories");
    // the port computes what the Rust controller does, to the bit
    assert_eq!(
        runs[0].0,
        rust_goto_slot_digest(&file),
        "python/examples/goto_slot.py vs examples/goto-slot (in-process)"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_python_controller_that_raises_is_restarted_under_the_restart_policy() {
    let dir = out_dir("python-goto-slot-raise");
    let file = scenario(
        &dir,
        "raise_at_s = 20.0",
        "[restart]\npolicy = \"on-failure\"\nmax_restarts = 1\nwindow_s = 60.0\nbackoff_s = 0.5\n",
    );
    let run = dir.join("run");
    let out = run_py(&file, &run);
    let m = metrics(&run);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{err}\n{m}");
    assert_eq!(m["success"], true, "{m}");
    // the exception came out of the controller, with its traceback
    assert!(
        err.contains("RuntimeError: goto-slot: raise_at_s reached at t = 20.0 s (test hook)"),
        "{err}"
    );
    // the process that raised and its successor (which rejoined, hook disarmed)
    assert_every_ugv_restarted_once(&run, 5, 1);
    // without a restart policy the same exception fails the run, loudly
    let file = scenario(&dir, "raise_at_s = 20.0", "");
    let run = dir.join("run-never");
    let out = run_py(&file, &run);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains("died without a scheduled fault"), "{err}");
    assert!(run.join("error.txt").is_file());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_python_controller_that_cannot_be_built_fails_the_run_naming_why() {
    let dir = out_dir("python-goto-slot-bad-param");
    let file = scenario(&dir, "galn = 2.0", "");
    let run = dir.join("run");
    let out = run_py(&file, &run);
    assert_ne!(out.status.code(), Some(0));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("unknown parameter `galn`"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}
