//! Recordings (run.mcap), pictures (`swarm plot`) and replay (`swarm replay`), end to end
//! on the real binary:
//!
//! - a `--record` run's run.mcap, read by an independent reader (the `mcap` package from
//!   PyPI, in .venv), has every channel with its schema, message counts that agree with
//!   metrics.json, and sim-time stamps;
//! - every message of it on a `foxglove.*` channel is valid by Foxglove's own JSON
//!   Schemas (`@foxglove/schemas`), read with the official TypeScript reader
//!   (`@mcap/core`: tests/js/check-mcap.mjs), and every other by the schema it carries;
//! - the default recording holds the view channels and none of the replay ones;
//! - the PNG and SVG pictures are valid files, the same for the same run, and change when
//!   the trajectory changes;
//! - every vehicle of a recorded kinematic-5 run and of a crash-and-restart run replays
//!   bit for bit; a changed gain is reported at its first divergence (tick, field, both
//!   values) with exit status 3.

mod common;

use common::*;
use std::path::Path;
use std::process::Stdio;
use std::time::Duration;

fn record_run(scenario: Option<&Path>, extra: &[&str], name: &str) -> std::path::PathBuf {
    let dir = out_dir(name);
    let mut args: Vec<String> = vec!["run".into()];
    if let Some(s) = scenario {
        args.push(s.display().to_string());
    }
    args.extend(["--out".into(), dir.display().to_string(), "-q".into()]);
    args.extend(extra.iter().map(|s| s.to_string()));
    let out = swarm().args(&args).stdin(Stdio::null()).output().expect("swarm run");
    assert!(
        out.status.success(),
        "swarm {args:?}: {}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    dir
}

/// What the Python `mcap` reader finds in a run.mcap: per topic its schema, encodings,
/// message count and whether the stamps are sim time (log_time = t_s × 1e9, in order).
const READER: &str = r#"
import json, sys
from mcap.reader import make_reader
path = sys.argv[1]
topics = {}
last_time = {}
max_time = 0
with open(path, "rb") as f:
    reader = make_reader(f)
    summary = reader.get_summary()
    for schema, channel, message in reader.iter_messages(log_time_order=False):
        t = topics.setdefault(channel.topic, {
            "schema": schema.name if schema else None,
            "schema_encoding": schema.encoding if schema else None,
            "schema_ok": False,
            "message_encoding": channel.message_encoding,
            "count": 0, "sim_time_ok": True, "in_order": True,
            "dropped_by": {},
        })
        if schema is not None and not t["schema_ok"]:
            js = json.loads(schema.data)
            t["schema_ok"] = js.get("title") == schema.name and js.get("type") == "object"
        t["count"] += 1
        body = json.loads(message.data)
        if "t_s" in body and round(body["t_s"] * 1e9) != message.log_time:
            t["sim_time_ok"] = False
        if message.log_time < last_time.get(channel.topic, 0):
            t["in_order"] = False
        last_time[channel.topic] = message.log_time
        max_time = max(max_time, message.log_time)
        if channel.topic == "/radio/dropped":
            r = body["dropped"]
            t["dropped_by"][r] = t["dropped_by"].get(r, 0) + 1
        if channel.topic == "/radio/stats":
            t["last"] = body
    f.seek(0)
    reader = make_reader(f)
    metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    f.seek(0)
    reader = make_reader(f)
    attachments = {a.name: a.data.decode() for a in reader.iter_attachments()}
print(json.dumps({
    "topics": topics, "max_time_ns": max_time, "metadata": metadata,
    "attachments": attachments,
    "statistics_messages": summary.statistics.message_count if summary and summary.statistics else None,
}))
"#;

fn python_read(mcap: &Path) -> serde_json::Value {
    let out = std::process::Command::new(python())
        .args(["-c", READER, &mcap.display().to_string()])
        .stdin(Stdio::null())
        .output()
        .expect("python");
    assert!(out.status.success(), "reader: {}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).expect("reader output")
}

fn sum_links(m: &serde_json::Value, field: &str) -> u64 {
    m["links"]
        .as_object()
        .expect("links")
        .values()
        .map(|l| l[field].as_u64().unwrap_or(0))
        .sum()
}

#[test]
fn a_recorded_run_reads_back_with_the_python_mcap_reader_and_agrees_with_metrics_json() {
    // an impaired radio (losses of several kinds), a full recording
    let file = repo().join("configs/faults/kinematic-5-impaired.toml");
    let dir = record_run(Some(&file), &["--record", "--no-plot"], "rec-python");
    let m = metrics(&dir);
    let r = python_read(&dir.join("run.mcap"));
    let topics = r["topics"].as_object().expect("topics");
    let n_ugvs = m["n_ugvs"].as_u64().unwrap();
    let ticks = m["ticks"].as_u64().unwrap();
    // every channel, with its schema (JSON Schema, titled by its name) and JSON messages
    let mut expect: Vec<(String, &str)> = vec![
        ("/scene".into(), "foxglove.SceneUpdate"),
        ("/tf".into(), "foxglove.FrameTransforms"),
        ("/log".into(), "foxglove.Log"),
        ("/formation".into(), "swarm.Formation"),
        ("/radio/stats".into(), "swarm.RadioStats"),
        ("/radio/sent".into(), "swarm.RadioCopy"),
        ("/radio/dropped".into(), "swarm.RadioCopy"),
        ("/radio/delivered".into(), "swarm.RadioDelivered"),
    ];
    for v in std::iter::once("uav-0".to_string()).chain((0..n_ugvs).map(|k| format!("ugv-{k}"))) {
        expect.push((format!("/vehicle/{v}/state"), "swarm.VehicleState"));
        expect.push((format!("/vehicle/{v}/input"), "swarm.VehicleInput"));
        expect.push((format!("/vehicle/{v}/output"), "swarm.VehicleOutput"));
    }
    for (topic, schema) in &expect {
        let t = &topics
            .get(topic)
            .unwrap_or_else(|| panic!("no channel {topic}: {:?}", topics.keys()));
        assert_eq!(t["schema"], *schema, "{topic}");
        assert_eq!(t["schema_encoding"], "jsonschema", "{topic}");
        assert_eq!(
            t["schema_ok"], true,
            "{topic}: its schema is no JSON Schema titled {schema}"
        );
        assert_eq!(t["message_encoding"], "json", "{topic}");
        assert_eq!(t["sim_time_ok"], true, "{topic}: a log_time is not its t_s in ns");
        assert_eq!(t["in_order"], true, "{topic}: stamps out of order");
        assert!(t["count"].as_u64().unwrap() > 0, "{topic} is empty");
    }
    assert_eq!(topics.len(), expect.len(), "channels: {:?}", topics.keys());
    let count = |t: &str| topics[t]["count"].as_u64().unwrap();
    // radio: one /radio/sent per copy metrics.json counts, one /radio/dropped per drop, by reason
    assert_eq!(count("/radio/sent"), sum_links(&m, "sent"));
    assert_eq!(count("/radio/dropped"), sum_links(&m, "dropped"));
    assert!(sum_links(&m, "dropped") > 0, "the impaired radio dropped nothing");
    for (reason, n) in topics["/radio/dropped"]["dropped_by"].as_object().unwrap() {
        assert_eq!(n.as_u64().unwrap(), sum_links(&m, reason), "dropped by {reason}");
    }
    // delivered: every copy on its way, but those still in flight at the end
    let delivered = count("/radio/delivered");
    let scheduled = sum_links(&m, "delivered");
    assert!(
        delivered <= scheduled && delivered + 100 >= scheduled,
        "{delivered} delivered of {scheduled}"
    );
    // one input and one answer per tick for each vehicle (no process fault in this run)
    for v in std::iter::once("uav-0".to_string()).chain((0..n_ugvs).map(|k| format!("ugv-{k}"))) {
        assert_eq!(count(&format!("/vehicle/{v}/input")), ticks, "{v}");
        assert_eq!(count(&format!("/vehicle/{v}/output")), ticks, "{v}");
        // states at trajectory.csv's rate: its rows of this vehicle
        assert_eq!(
            count(&format!("/vehicle/{v}/state")) as usize,
            trajectory_rows(&dir) / (n_ugvs as usize + 1),
            "{v}"
        );
    }
    // the radio's counters never run ahead of the end's
    let last = &topics["/radio/stats"]["last"]["links"];
    for (link, l) in m["links"].as_object().unwrap() {
        assert!(last[link]["sent"].as_u64().unwrap() <= l["sent"].as_u64().unwrap());
    }
    // sim time: the last stamp is the run's end (within one tick), not the wall clock
    let end_ns = m["sim_time_s"].as_f64().unwrap() * 1e9;
    let max = r["max_time_ns"].as_f64().unwrap();
    assert!(
        max <= end_ns + 1.0 && max >= end_ns - 2.1e7,
        "last stamp {max} ns, run ended {end_ns} ns"
    );
    // the summary's statistics count every message
    let total: u64 = topics.values().map(|t| t["count"].as_u64().unwrap()).sum();
    assert_eq!(r["statistics_messages"].as_u64(), Some(total));
    // metadata and the scenario attached
    let meta = &r["metadata"]["swarm"];
    assert_eq!(meta["scenario"], m["scenario"]);
    assert_eq!(meta["seed"], m["seed"].to_string());
    assert_eq!(meta["mode"], "lockstep");
    assert_eq!(meta["detail"], "full");
    let toml = std::fs::read_to_string(dir.join("scenario.toml")).unwrap();
    assert_eq!(r["attachments"]["scenario.toml"], toml);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn every_foxglove_message_of_a_recording_is_valid_by_foxgloves_own_schemas() {
    // an impaired radio (faults, losses: every kind of log line), a full recording
    let file = repo().join("configs/faults/kinematic-5-impaired.toml");
    let dir = record_run(Some(&file), &["--record", "--no-plot"], "rec-schemas");
    let out = node_script("check-mcap.mjs", &[dir.join("run.mcap").to_str().unwrap()]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for (topic, schema) in [
        ("/scene", "foxglove.SceneUpdate"),
        ("/tf", "foxglove.FrameTransforms"),
        ("/log", "foxglove.Log"),
    ] {
        let line = stdout
            .lines()
            .find(|l| l.starts_with(&format!("{topic}\t{schema}\t")))
            .unwrap_or_else(|| panic!("{topic} not read: {stdout}"));
        assert!(line.contains("\t0 invalid\t(@foxglove/schemas)"), "{line}");
        assert!(!line.contains("\t0 messages"), "{line}");
    }
    assert!(stdout.contains(", 0 invalid"), "{stdout}");
    // the check fails on an invalid message: a scene whose entities are no array
    let bad = dir.join("bad.mcap");
    {
        let mut w = mcap::Writer::new(std::io::BufWriter::new(std::fs::File::create(&bad).unwrap())).unwrap();
        let schema = w
            .add_schema("foxglove.SceneUpdate", "jsonschema", b"{\"type\": \"object\"}")
            .unwrap();
        let ch = w
            .add_channel(schema, "/scene", "json", &std::collections::BTreeMap::new())
            .unwrap();
        for (k, body) in [
            r#"{"deletions": [], "entities": []}"#,
            r#"{"deletions": [], "entities": 3}"#,
        ]
        .iter()
        .enumerate()
        {
            let h = mcap::records::MessageHeader {
                channel_id: ch,
                sequence: k as u32,
                log_time: k as u64,
                publish_time: k as u64,
            };
            w.write_to_known_channel(&h, body.as_bytes()).unwrap();
        }
        w.finish().unwrap();
    }
    let out = node_script("check-mcap.mjs", &[bad.to_str().unwrap()]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(1), "{stdout}");
    assert!(stdout.contains("1 messages valid, 1 invalid"), "{stdout}");
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("/scene at 1 ns"),
        "{stdout}"
    );
}

#[test]
fn the_default_recording_holds_the_view_channels_and_not_the_replay_ones() {
    let dir = record_run(None, &["--no-plot", "--in-process"], "rec-view");
    let rec = swarm_record::Recording::open(&dir.join("run.mcap")).expect("run.mcap");
    for t in [
        "/scene",
        "/tf",
        "/log",
        "/formation",
        "/radio/stats",
        "/vehicle/ugv-4/state",
    ] {
        assert!(!rec.topic(t).is_empty(), "{t} is empty");
    }
    for t in ["/vehicle/ugv-0/input", "/vehicle/uav-0/output", "/radio/sent"] {
        assert!(!rec.messages.contains_key(t), "{t} is in the default recording");
    }
    assert!(!dir.join("run.mcap.part").exists());
    // --no-record writes none, and no earlier run's is left
    let out = swarm()
        .args([
            "run",
            "--out",
            &dir.display().to_string(),
            "-q",
            "--no-record",
            "--in-process",
        ])
        .output()
        .unwrap();
    assert!(out.status.success());
    assert!(!dir.join("run.mcap").exists(), "an earlier run's run.mcap was left");
    let _ = std::fs::remove_dir_all(&dir);
}

/// Checks a PNG file's structure: signature, IHDR of `size`, every chunk's CRC, IDAT, IEND.
fn assert_valid_png(path: &Path, size: (u32, u32)) {
    let b = std::fs::read(path).unwrap();
    assert_eq!(&b[..8], b"\x89PNG\r\n\x1a\n", "{}", path.display());
    let crc = |data: &[u8]| {
        let mut c: u32 = 0xffff_ffff;
        for &x in data {
            c ^= x as u32;
            for _ in 0..8 {
                c = if c & 1 != 0 { 0xedb8_8320 ^ (c >> 1) } else { c >> 1 };
            }
        }
        !c
    };
    let (mut at, mut kinds) = (8, Vec::new());
    while at + 12 <= b.len() {
        let len = u32::from_be_bytes(b[at..at + 4].try_into().unwrap()) as usize;
        let kind = &b[at + 4..at + 8];
        let body = &b[at + 4..at + 8 + len];
        let stored = u32::from_be_bytes(b[at + 8 + len..at + 12 + len].try_into().unwrap());
        assert_eq!(
            crc(body),
            stored,
            "{}: bad CRC in {:?}",
            path.display(),
            String::from_utf8_lossy(kind)
        );
        if kind == b"IHDR" {
            let w = u32::from_be_bytes(b[at + 8..at + 12].try_into().unwrap());
            let h = u32::from_be_bytes(b[at + 12..at + 16].try_into().unwrap());
            assert_eq!((w, h), size, "{}", path.display());
        }
        kinds.push(String::from_utf8_lossy(kind).into_owned());
        at += 12 + len;
    }
    assert_eq!(at, b.len(), "{}: trailing bytes", path.display());
    assert_eq!(kinds.first().map(String::as_str), Some("IHDR"));
    assert!(kinds.iter().any(|k| k == "IDAT"));
    assert_eq!(kinds.last().map(String::as_str), Some("IEND"));
}

fn assert_valid_svg(path: &Path, must_say: &[&str]) {
    let s = std::fs::read_to_string(path).unwrap();
    assert!(s.trim_start().starts_with("<svg"), "{}", path.display());
    assert!(s.trim_end().ends_with("</svg>"), "{}", path.display());
    assert_eq!(s.matches("<svg").count(), 1);
    for w in must_say {
        assert!(s.contains(w), "{} does not say {w:?}", path.display());
    }
}

/// A run of processes is drawn as soon as the world has written its recording, while
/// its processes end: here ugv-1 is frozen (SIGSTOP) from t = 1 s to past the end, so the
/// supervisor waits its whole grace (1.5 s) for it after the world's results, then kills
/// it; the pictures are finished before processes.json (written once every process is
/// gone) and are the very bytes `swarm plot` draws of the run afterwards.
#[test]
fn a_run_of_processes_is_drawn_while_its_processes_end() {
    let toml = std::fs::read_to_string(repo().join("configs/faults/kinematic-5-freeze-ugv1.toml"))
        .unwrap()
        .replace("time_limit_s = 180.0", "time_limit_s = 4.0")
        .replace("at_s = 20.0\nduration_s = 5.0", "at_s = 1.0\nduration_s = 60.0");
    assert!(toml.contains("duration_s = 60.0") && toml.contains("time_limit_s = 4.0"));
    let file = out_dir("plot-beside-shutdown").with_extension("toml");
    std::fs::write(&file, toml).unwrap();
    let dir = record_run(Some(&file), &[], "plot-beside-shutdown");
    let mtime = |f: &str| {
        std::fs::metadata(dir.join(f))
            .and_then(|m| m.modified())
            .unwrap_or_else(|e| panic!("{f}: {e}"))
    };
    let ended = mtime("processes.json");
    let pictures = ["xy", "uav", "formation", "radio"]
        .iter()
        .flat_map(|n| [format!("{n}.png"), format!("{n}.svg")]);
    let mut drawn = Vec::new();
    for f in pictures {
        assert!(
            mtime(&f) <= ended,
            "{f} was drawn after the processes had ended ({:?} after processes.json)",
            mtime(&f).duration_since(ended).unwrap_or_default()
        );
        drawn.push((f.clone(), std::fs::read(dir.join(&f)).unwrap()));
    }
    let out = swarm().args(["plot", &dir.display().to_string()]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    for (f, bytes) in drawn {
        assert!(
            std::fs::read(dir.join(&f)).unwrap() == bytes,
            "{f} is not what `swarm plot` draws"
        );
    }
    let _ = std::fs::remove_file(&file);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_pictures_are_valid_reproducible_and_follow_the_trajectory() {
    let a = record_run(None, &["--in-process", "--record"], "plot-a");
    let figures = [
        (
            "xy",
            (900, 820),
            vec!["x (m)", "y (m)", "ugv-4", "uav-0", "formation circle"],
        ),
        ("uav", (1400, 820), vec!["t (s)", "reference", "roll"]),
        ("formation", (1200, 820), vec!["nearest UGV", "radius error"]),
        ("radio", (1200, 560), vec!["copies / s", "sent (copies)"]),
    ];
    for (name, size, words) in &figures {
        assert_valid_png(&a.join(format!("{name}.png")), *size);
        assert_valid_svg(&a.join(format!("{name}.svg")), words);
    }
    let read = |d: &Path, f: &str| std::fs::read(d.join(f)).unwrap();
    let first = read(&a, "xy.png");
    // `swarm plot` draws the same pictures again, byte for byte
    let out = swarm().args(["plot", &a.display().to_string()]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(read(&a, "xy.png"), first, "the same run drew another picture");
    // one UGV starting elsewhere, another trajectory: other pictures
    let toml = std::fs::read_to_string(a.join("scenario.toml")).unwrap();
    let first_start = "[[ugvs]]\nx_m = -12.0";
    assert!(toml.contains(first_start), "the first start moved");
    let moved = out_dir("plot-moved").with_extension("toml");
    std::fs::write(&moved, toml.replacen(first_start, "[[ugvs]]\nx_m = -11.0", 1)).unwrap();
    let b = record_run(Some(&moved), &["--in-process"], "plot-b");
    for f in ["xy.png", "xy.svg", "formation.png", "formation.svg"] {
        assert!(read(&a, f) != read(&b, f), "{f} did not change with the trajectory");
    }
    let _ = std::fs::remove_file(&moved);
    // a directory with no recording is refused with exit 2, naming the file
    let empty = out_dir("plot-empty");
    std::fs::create_dir_all(&empty).unwrap();
    std::fs::copy(a.join("scenario.toml"), empty.join("scenario.toml")).unwrap();
    let out = swarm().args(["plot", &empty.display().to_string()]).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("run.mcap"));
    for d in [a, b, empty] {
        let _ = std::fs::remove_dir_all(d);
    }
}

fn replay(dir: &Path, vehicle: &str, scenario: Option<&Path>) -> (Option<i32>, String) {
    let mut c = swarm();
    c.args(["replay", &dir.display().to_string(), vehicle]);
    if let Some(s) = scenario {
        c.args(["--scenario", &s.display().to_string()]);
    }
    let out = c.stdin(Stdio::null()).output().unwrap();
    (
        out.status.code(),
        format!(
            "{}{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        ),
    )
}

#[test]
fn every_vehicle_of_a_recorded_run_replays_bit_for_bit_and_a_changed_gain_diverges() {
    let dir = record_run(None, &["--record", "--no-plot"], "replay-k5");
    for v in ["uav-0", "ugv-0", "ugv-1", "ugv-2", "ugv-3", "ugv-4"] {
        let (code, text) = replay(&dir, v, None);
        assert_eq!(code, Some(0), "{v}: {text}");
        assert!(text.contains("all identical bit for bit"), "{v}: {text}");
    }
    // a changed gain: the first answer that differs, with the field and both values
    let toml = std::fs::read_to_string(dir.join("scenario.toml")).unwrap();
    assert!(toml.contains("k_lin = 0.8"), "the kinematic gain moved");
    let changed = dir.join("changed.toml");
    std::fs::write(&changed, toml.replace("k_lin = 0.8", "k_lin = 0.81")).unwrap();
    let (code, text) = replay(&dir, "ugv-2", Some(&changed));
    assert_eq!(code, Some(3), "{text}");
    assert!(text.contains("DIVERGED at tick"), "{text}");
    assert!(
        text.contains("field command.u1_mps") || text.contains("field command.u2_radps"),
        "{text}"
    );
    assert!(text.contains("recorded ") && text.contains("replayed "), "{text}");
    // an unknown vehicle and a recording without inputs are refused (exit 2)
    let (code, text) = replay(&dir, "ugv-9", None);
    assert_eq!(code, Some(2), "{text}");
    let view = record_run(None, &["--no-plot", "--in-process"], "replay-view");
    let (code, text) = replay(&view, "ugv-1", None);
    assert_eq!(code, Some(2), "{text}");
    assert!(text.contains("--record"), "{text}");
    // a realtime recording is refused: its answers are not one per input
    let mut m = metrics(&dir);
    m["mode"] = "realtime".into();
    std::fs::write(dir.join("metrics.json"), m.to_string()).unwrap();
    let (code, text) = replay(&dir, "ugv-1", None);
    assert_eq!(code, Some(2), "{text}");
    assert!(text.contains("realtime"), "{text}");
    for d in [dir, view] {
        let _ = std::fs::remove_dir_all(d);
    }
}

#[test]
fn every_vehicle_of_a_crash_and_restart_run_replays_bit_for_bit() {
    let file = repo().join("configs/faults/kinematic-5-crash-restart.toml");
    let dir = record_run(Some(&file), &["--record", "--no-plot"], "replay-crash");
    let m = metrics(&dir);
    assert!(
        m["events"]
            .as_array()
            .unwrap()
            .iter()
            .any(|e| e["event"].as_str().unwrap_or("").contains("restart")),
        "no restart in {:?}",
        m["events"]
    );
    // the supervisor's account of the processes is in the log: started, the crash's
    // SIGKILL, the restart
    let rec = swarm_record::Recording::open(&dir.join("run.mcap")).unwrap();
    let log: Vec<serde_json::Value> = rec.decode("/log").unwrap().into_iter().map(|(_, v)| v).collect();
    let said = |name: &str, what: &str| {
        log.iter().any(|l| {
            l["name"] == name
                && l["message"]
                    .as_str()
                    .is_some_and(|m| m.starts_with("supervisor: ") && m.contains(what))
        })
    };
    for v in ["uav-0", "ugv-0", "ugv-4"] {
        assert!(said(v, "as pid"), "no start of {v} in {log:?}");
    }
    assert!(said("ugv-0", "SIGKILL sent to pid"), "{log:?}");
    assert!(said("ugv-0", "restarted as pid"), "{log:?}");
    for v in ["uav-0", "ugv-0", "ugv-1", "ugv-2", "ugv-3", "ugv-4"] {
        let (code, text) = replay(&dir, v, None);
        assert_eq!(code, Some(0), "{v}: {text}");
        assert!(text.contains("all identical bit for bit"), "{v}: {text}");
        if v == "ugv-0" {
            assert!(text.contains("1 restart(s) rebuilt the controller"), "{text}");
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// A world that dies (SIGKILL) cannot finish its recording: the run directory keeps
/// `run.mcap.part` with every whole second written (a chunk is closed every second of sim
/// time), and `swarm plot` draws it, saying it is unfinished.
#[test]
fn a_world_that_dies_leaves_a_recording_that_still_plots() {
    let dir = out_dir("rec-world-dies");
    let mut run = spawn_run(&["--mode", "realtime", "--no-plot"], &dir);
    let part = dir.join("run.mcap.part");
    // a few seconds recorded (about 11 KiB per second)
    let recorded = wait_for(Duration::from_secs(30), || {
        std::fs::metadata(&part).is_ok_and(|m| m.len() > 30_000)
    });
    let world = children_of(run.id() as i32).into_iter().find(|p| comm(*p) == "world");
    if let Some(w) = world {
        // SAFETY: kill with a pid we just read and a valid signal.
        unsafe {
            libc::kill(w, libc::SIGKILL);
        }
    }
    let (status, _) = wait_exit(&mut run, Duration::from_secs(30));
    assert!(recorded, "run.mcap.part never grew");
    assert!(world.is_some(), "no world process");
    assert_eq!(status.code(), Some(1), "a dead world is a failed run: {status}");
    assert!(!dir.join("run.mcap").exists());
    assert!(part.exists(), "the unfinished recording was not kept");
    let out = swarm().args(["plot", &dir.display().to_string()]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("unfinished recording"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let rec = swarm_record::Recording::open_run(&dir).unwrap();
    let states = rec.topic("/vehicle/ugv-0/state");
    assert!(states.len() >= 10, "{} states of ugv-0 survived", states.len());
    assert!(dir.join("xy.png").is_file());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_byzantine_run_marks_its_lies_in_the_log_and_the_radio_picture_and_replays() {
    // as processes: the world process rewrites the liars' messages, as the in-process
    // runner does (tests/determinism.rs holds the two to the same digests)
    let file = repo().join("configs/faults/kinematic-5-byzantine.toml");
    let dir = record_run(Some(&file), &["--record"], "byzantine");
    let m = metrics(&dir);
    assert_eq!(m["success"], true, "{m}");
    assert!(m["lies"]["ugv-2"].as_u64().unwrap_or(0) > 0, "{}", m["lies"]);
    assert!(m["lies"]["ugv-4"].as_u64().unwrap_or(0) > 0, "{}", m["lies"]);
    assert!(
        m["links"]["ugv_to_ugv"]["lies"].as_u64().unwrap_or(0) > 0,
        "{}",
        m["links"]
    );
    let rec = swarm_record::Recording::open(&dir.join("run.mcap")).unwrap();
    let log: Vec<serde_json::Value> = rec.decode("/log").unwrap().into_iter().map(|(_, v)| v).collect();
    for (who, what) in [("ugv-2", "byzantine (offset)"), ("ugv-4", "byzantine (stale)")] {
        assert!(
            log.iter().any(|l| l["name"] == who && l["message"] == what),
            "no {what} of {who} in {log:?}"
        );
    }
    assert_valid_svg(&dir.join("radio.svg"), &["lies (rewritten by the world)"]);
    // the liar replays its own (true) answers; a listener replays on the lies it heard
    for v in ["ugv-2", "ugv-0"] {
        let (code, text) = replay(&dir, v, None);
        assert_eq!(code, Some(0), "{v}: {text}");
        assert!(text.contains("all identical bit for bit"), "{v}: {text}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
