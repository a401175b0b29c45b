//! End-to-end tests of `swarm sweep`: the real binary runs the smoke sweep
//! (configs/sweeps/smoke.toml, 8 short lockstep runs, each a world and three vehicle
//! processes) and the files it writes are checked.

mod common;

use common::*;
use std::path::{Path, PathBuf};
use std::process::{Output, Stdio};

fn smoke() -> String {
    repo().join("configs/sweeps/smoke.toml").display().to_string()
}

fn sweep(args: &[&str]) -> Output {
    swarm()
        .arg("sweep")
        .args(args)
        .stdin(Stdio::null())
        .output()
        .expect("run swarm sweep")
}

fn sweep_ok(args: &[&str]) -> String {
    let out = sweep(args);
    assert!(
        out.status.success(),
        "swarm sweep {args:?} failed: {}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn read(p: &Path) -> String {
    std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// A minimal well-formedness check of an SVG file: an `<svg>` root and balanced tags.
fn check_svg(text: &str) {
    let mut stack: Vec<String> = Vec::new();
    let mut rest = text.trim();
    let mut roots = 0;
    let mut elements = 0;
    while let Some(open) = rest.find('<') {
        let close = rest[open..].find('>').expect("unclosed tag") + open;
        let tag = &rest[open + 1..close];
        rest = &rest[close + 1..];
        if tag.starts_with('?') || tag.starts_with('!') {
            continue;
        }
        elements += 1;
        if let Some(name) = tag.strip_prefix('/') {
            let top = stack.pop().expect("closing tag without an opening one");
            assert_eq!(top, name.trim(), "mismatched tags");
            continue;
        }
        let name = tag
            .split_whitespace()
            .next()
            .unwrap_or("")
            .trim_end_matches('/')
            .to_string();
        if stack.is_empty() {
            assert_eq!(name, "svg", "the root element must be <svg>");
            roots += 1;
        }
        if !tag.ends_with('/') {
            stack.push(name);
        }
    }
    assert!(stack.is_empty(), "unclosed elements: {stack:?}");
    assert_eq!(roots, 1);
    assert!(rest.trim().is_empty(), "text after the root element");
    assert!(elements > 50, "only {elements} elements");
}

fn run_dir(out: &Path, name: &str) -> PathBuf {
    out.join("runs").join(name)
}

#[test]
fn smoke_sweep_writes_its_results_reproducibly_and_resumes() {
    let a = out_dir("sweep-a");
    let b = out_dir("sweep-b");
    let (a_s, b_s) = (a.to_str().unwrap(), b.to_str().unwrap());
    let stdout = sweep_ok(&[&smoke(), "--out", a_s, "--jobs", "2", "-q"]);
    assert!(stdout.contains("resumed 0 of 8 runs"), "{stdout}");

    // every success rate with its exact 95 % interval: 2 of 2 is 15.8 % to 100 %
    let cells = read(&a.join("cells.csv"));
    let rows: Vec<Vec<&str>> = cells.lines().map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), 5, "{cells}");
    let col = |name: &str| {
        rows[0]
            .iter()
            .position(|h| *h == name)
            .unwrap_or_else(|| panic!("no {name}: {cells}"))
    };
    let (lo, hi, ok) = (col("success_ci_low"), col("success_ci_high"), col("successes"));
    for r in &rows[1..] {
        if r[ok] == "2" {
            assert!((r[lo].parse::<f64>().unwrap() - 0.158_113_883).abs() < 1e-6, "{cells}");
            assert_eq!(r[hi], "1", "{cells}");
        }
    }
    assert!(read(&a.join("summary.md")).contains("95 % CI"));

    // results.csv: a header and 8 rows in grid order then seed, all of one width.
    let csv = read(&a.join("results.csv"));
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines.len(), 9, "{csv}");
    let head: Vec<&str> = lines[0].split(',').collect();
    assert_eq!(
        head[..14],
        [
            "cell",
            "radio.uav_to_ugv.loss",
            "radio.uav_to_ugv.delay_s",
            "seed",
            "status",
            "success",
            "time_to_formation_s",
            "radius_error_max_m",
            "spacing_error_max_deg",
            "heading_error_max_deg",
            "min_separation_m",
            "sent",
            "delivered",
            "dropped",
        ]
    );
    for k in [
        "uav_to_ugv.sent",
        "uav_to_ugv.dropped",
        "ugv_to_ugv.delivered",
        "end_reason",
    ] {
        assert!(head.contains(&k), "no column {k}: {head:?}");
    }
    let col = |name: &str| head.iter().position(|h| *h == name).unwrap();
    let rows: Vec<Vec<&str>> = lines[1..].iter().map(|l| l.split(',').collect()).collect();
    let expect = [
        ("0", "0.2"),
        ("0", "0.2"),
        ("0", "0.6"),
        ("0", "0.6"),
        ("0.3", "0.2"),
        ("0.3", "0.2"),
        ("0.3", "0.6"),
        ("0.3", "0.6"),
    ];
    for (i, (r, (loss, delay))) in rows.iter().zip(expect).enumerate() {
        assert_eq!(r.len(), head.len(), "row {i}: {r:?}");
        assert_eq!((r[1], r[2]), (loss, delay), "row {i}");
        assert_eq!(r[3], if i % 2 == 0 { "1" } else { "2" }, "row {i}");
        assert_eq!(r[col("status")], "ok");
        let sent: u64 = r[col("sent")].parse().unwrap();
        let delivered: u64 = r[col("delivered")].parse().unwrap();
        let dropped: u64 = r[col("dropped")].parse().unwrap();
        assert_eq!(sent, delivered + dropped, "row {i}");
        let uav_dropped: u64 = r[col("uav_to_ugv.dropped")].parse().unwrap();
        assert_eq!(
            uav_dropped > 0,
            loss != "0",
            "row {i}: loss {loss}, dropped {uav_dropped}"
        );
        // each run is a normal run directory
        let dir = run_dir(&a, &format!("{}-s{}", r[0], r[3]));
        for f in ["scenario.toml", "metrics.json", "trajectory.csv", "processes.json"] {
            assert!(dir.join(f).is_file(), "{}/{f}", dir.display());
        }
        assert_eq!(processes(&dir).len(), 4, "world + uav + 2 ugvs");
        let m = metrics(&dir);
        assert_eq!(m["seed"].as_u64().unwrap().to_string(), r[3]);
        assert_eq!(m["success"].to_string(), r[col("success")]);
    }
    let summary = read(&a.join("summary.md"));
    assert!(
        summary.contains("| `radio.uav_to_ugv.loss` | `radio.uav_to_ugv.delay_s` | success |"),
        "{summary}"
    );
    assert_eq!(
        summary.lines().filter(|l| l.starts_with("| 0")).count(),
        4 + 2,
        "{summary}"
    );
    let svg = read(&a.join("plot.svg"));
    let png = std::fs::read(a.join("plot.png")).expect("plot.png");
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n", "plot.png is no PNG");
    check_svg(&svg);
    assert!(svg.contains("success rate") && svg.contains("median time to formation"));

    // Again on the same directory: nothing is rerun, the same files come out.
    let probe = run_dir(&a, "00_loss=0_delay_s=0.2-s1").join("metrics.json");
    let mtime = std::fs::metadata(&probe).unwrap().modified().unwrap();
    let stdout = sweep_ok(&[&smoke(), "--out", a_s, "-q"]);
    assert!(
        stdout.contains("resumed 8 of 8 runs") && stdout.contains("ran 0"),
        "{stdout}"
    );
    assert_eq!(std::fs::metadata(&probe).unwrap().modified().unwrap(), mtime);
    assert_eq!(read(&a.join("results.csv")), csv);

    // A run without metrics, and one whose resolved scenario changed, are run again.
    std::fs::remove_file(run_dir(&a, "01_loss=0_delay_s=0.6-s2").join("metrics.json")).unwrap();
    let changed = run_dir(&a, "03_loss=0.3_delay_s=0.6-s1").join("scenario.toml");
    std::fs::write(&changed, read(&changed).replace("seed = 1", "seed = 99")).unwrap();
    let stdout = sweep_ok(&[&smoke(), "--out", a_s, "-q"]);
    assert!(
        stdout.contains("resumed 6 of 8 runs") && stdout.contains("ran 2"),
        "{stdout}"
    );
    assert_eq!(read(&a.join("results.csv")), csv);

    // A fresh directory, one run at a time: byte-identical results.
    let stdout = sweep_ok(&[&smoke(), "--out", b_s, "--jobs", "1", "-q"]);
    assert!(stdout.contains("resumed 0 of 8 runs"), "{stdout}");
    assert_eq!(
        read(&b.join("results.csv")),
        csv,
        "results.csv differs between two sweeps"
    );
    assert_eq!(read(&b.join("summary.md")), summary);
    assert_eq!(read(&b.join("plot.svg")), svg);
}

/// Writes a sweep file over tests/data/short.toml with `body` (parameters and the like).
fn sweep_file(dir: &Path, name: &str, body: &str) -> String {
    std::fs::create_dir_all(dir).unwrap();
    let scenario = repo().join("tests/data/short.toml");
    let p = dir.join(format!("{name}.toml"));
    std::fs::write(
        &p,
        format!("name = \"{name}\"\nscenario = \"{}\"\n{body}\n", scenario.display()),
    )
    .unwrap();
    p.display().to_string()
}

#[test]
fn invalid_sweeps_exit_2_naming_the_parameter_before_any_run() {
    let dir = out_dir("sweep-invalid");
    let cases = [
        (
            "seeds = 2\n[[parameters]]\npath = \"radio.uav_to_ugv.loss_typo\"\nvalues = [0.1]",
            "radio.uav_to_ugv.loss_typo",
        ),
        (
            "seeds = 2\n[[parameters]]\npath = \"radio.uav_to_ugv.loss\"\nvalues = [0.1, 1.5]",
            "radio.uav_to_ugv.loss",
        ),
        (
            "seeds = 2\n[[parameters]]\npath = \"ugvs.7.x_m\"\nvalues = [1.0]",
            "ugvs.7.x_m",
        ),
        (
            "seeds = 2\n[[parameters]]\npath = \"faults.0.at_s\"\nvalues = [1.0]",
            "faults.0.at_s",
        ),
        (
            "seeds = 2\n[[parameters]]\npath = \"n_ugvs\"\nvalues = [2, 2.5]",
            "n_ugvs",
        ),
        (
            "seeds = 2\n[[parameters]]\npath = \"model\"\nvalues = [\"holonomic\"]",
            "model",
        ),
        ("seeds = 0", "seeds"),
        ("seeds = [1, 1]", "seeds"),
        ("seeds = 2\nseedz = 3", "seedz"),
        (
            "seeds = 2\n[[parameters]]\npath = \"time.time_limit_s\"\nvalue = [1.0]",
            "value",
        ),
    ];
    for (i, (body, needle)) in cases.iter().enumerate() {
        let f = sweep_file(&dir, &format!("bad-{i}"), body);
        let out_dir = dir.join(format!("out-{i}"));
        let out = sweep(&[&f, "--out", out_dir.to_str().unwrap(), "-q"]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "case {i}: {err}");
        assert!(
            err.contains(needle),
            "case {i}: the message does not name `{needle}`: {err}"
        );
        assert!(!out_dir.exists(), "case {i}: something ran");
    }
}

#[test]
fn n_ugvs_and_model_are_swept() {
    let dir = out_dir("sweep-n");
    let f = sweep_file(
        &dir,
        "n-model",
        "seeds = [4]\n[time]\n\n[[parameters]]\npath = \"model\"\nvalues = [\"kinematic\", \"dynamic\"]\n\
         [[parameters]]\npath = \"n_ugvs\"\nvalues = [2, 3]",
    );
    // `[time]` is not a field of a sweep file
    let out = sweep(&[&f, "--out", dir.join("x").to_str().unwrap(), "-q"]);
    assert_eq!(out.status.code(), Some(2));
    let f = sweep_file(
        &dir,
        "n-model",
        "seeds = [4]\n[[parameters]]\npath = \"model\"\nvalues = [\"kinematic\", \"dynamic\"]\n\
         [[parameters]]\npath = \"n_ugvs\"\nvalues = [2, 3]",
    );
    let out = dir.join("out");
    sweep_ok(&[&f, "--out", out.to_str().unwrap(), "-q"]);
    let csv = read(&out.join("results.csv"));
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines.len(), 5, "{csv}");
    let head: Vec<&str> = lines[0].split(',').collect();
    let alive = head.iter().position(|h| *h == "n_ugvs_alive").unwrap();
    for (l, (model, n)) in lines[1..].iter().zip([
        ("kinematic", "2"),
        ("kinematic", "3"),
        ("dynamic", "2"),
        ("dynamic", "3"),
    ]) {
        let r: Vec<&str> = l.split(',').collect();
        assert_eq!((r[1], r[2], r[alive]), (model, n, n), "{l}");
        let dir = run_dir(&out, &format!("{}-s4", r[0]));
        let m = metrics(&dir);
        assert_eq!(m["model"], model);
        assert_eq!(m["n_ugvs"].to_string(), n);
        assert_eq!(processes(&dir).len(), 2 + n.parse::<usize>().unwrap());
    }
}

/// CI's slice of the stress sweep (configs/sweeps/stress-short.toml): both models,
/// generated random, clustered, line and ring starts without and with seeded obstacles,
/// 2 to 32 UGVs, in-process. Every run must
/// form, none may overlap, stall or leave a fault unapplied; the layouts and obstacles
/// really differ between cells.
#[test]
fn stress_short_sweep_always_forms() {
    let out = out_dir("stress-short");
    let f = repo().join("configs/sweeps/stress-short.toml");
    sweep_ok(&[f.to_str().unwrap(), "--out", out.to_str().unwrap(), "-q"]);
    let csv = read(&out.join("results.csv"));
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines.len(), 1 + 48, "{csv}");
    let head: Vec<&str> = lines[0].split(',').collect();
    let col = |name: &str| {
        head.iter()
            .position(|h| *h == name)
            .unwrap_or_else(|| panic!("no {name}"))
    };
    let (success, reason, overlaps, alive, n) = (
        col("success"),
        col("end_reason"),
        col("overlaps"),
        col("n_ugvs_alive"),
        col("n_ugvs"),
    );
    let mut layouts = std::collections::BTreeSet::new();
    for l in &lines[1..] {
        let r: Vec<&str> = l.split(',').collect();
        assert_eq!((r[success], r[reason], r[overlaps]), ("true", "formation", "0"), "{l}");
        assert_eq!(r[alive], r[n], "{l}");
        let dir = run_dir(&out, &format!("{}-s{}", r[0], r[col("seed")]));
        let scenario = read(&dir.join("scenario.toml"));
        assert_eq!(
            scenario.matches("[[obstacles]]").count(),
            r[col("obstacles")].parse::<usize>().unwrap(),
            "{l}"
        );
        assert_eq!(
            scenario.matches("[[ugvs]]").count(),
            r[n].parse::<usize>().unwrap(),
            "{l}"
        );
        // the obstacles aside, a layout's starts differ with n and seed
        let starts: Vec<&str> = scenario.lines().filter(|l| l.starts_with("x_m")).take(3).collect();
        layouts.insert(starts.join(";"));
    }
    assert_eq!(layouts.len(), 12, "every (n, layout) starts differently");
    // an in-process sweep resumes too (regression: its runs' metrics say `in-process`,
    // which the resume took for another mode, so every run was redone)
    let again = sweep_ok(&[f.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert!(again.contains("resumed 48 of 48 runs, ran 0"), "{again}");
    let _ = std::fs::remove_dir_all(&out);
}

/// A sweep cannot run a user's controller executable in-process: refused before any run,
/// naming the field and the controller (the realtime mode likewise).
#[test]
fn an_in_process_sweep_of_user_controllers_or_realtime_is_refused() {
    let dir = out_dir("sweep-in-process");
    std::fs::create_dir_all(&dir).unwrap();
    let scenario = repo().join("configs/controllers/goto-slot.toml");
    for (name, body, want) in [
        (
            "controllers",
            format!("scenario = \"{}\"\nseeds = 1\nin_process = true\n", scenario.display()),
            "controllers.ugv",
        ),
        (
            "realtime",
            format!(
                "scenario = \"{}\"\nseeds = 1\nin_process = true\nmode = \"realtime\"\n",
                repo().join("tests/data/short.toml").display()
            ),
            "realtime",
        ),
    ] {
        let p = dir.join(format!("{name}.toml"));
        std::fs::write(&p, format!("name = \"{name}\"\n{body}")).unwrap();
        let out_path = dir.join(format!("out-{name}"));
        let out = sweep(&[p.to_str().unwrap(), "--out", out_path.to_str().unwrap(), "-q"]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{name}: {err}");
        assert!(err.contains("in_process") && err.contains(want), "{name}: {err}");
        assert!(!out_path.exists(), "{name}: something ran");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// Sweeps on a cluster: the shards of a sweep (`--shard I/N`), merged, give results.csv,
/// summary.md and plot.svg byte for byte as the unsharded sweep, for several N (N larger
/// than the number of runs too); a retried shard resumes; a merge with a shard missing,
/// twice, or from another grid says so.
#[test]
fn sharded_sweeps_merge_into_the_unsharded_results_byte_for_byte() {
    let dir = out_dir("sweep-shards");
    let f = sweep_file(
        &dir,
        "shards",
        "seeds = 3\nin_process = true\n[[parameters]]\npath = \"radio.uav_to_ugv.loss\"\nvalues = [0.0, 0.3]",
    );
    let full = dir.join("full");
    sweep_ok(&[&f, "--out", full.to_str().unwrap(), "-q"]);
    let files = ["results.csv", "summary.md", "plot.svg", "plot.png"];
    for n in [1usize, 2, 4, 7] {
        let shards: Vec<PathBuf> = (0..n).map(|i| dir.join(format!("n{n}/shard-{i}"))).collect();
        for (i, d) in shards.iter().enumerate() {
            let out = sweep_ok(&[&f, "--shard", &format!("{i}/{n}"), "--out", d.to_str().unwrap(), "-q"]);
            assert!(out.contains("manifest"), "{out}");
            assert!(!d.join("results.csv").exists(), "a shard writes no results");
            let m: serde_json::Value =
                serde_json::from_str(&read(&d.join(format!("manifest-{i}-of-{n}.json")))).unwrap();
            assert_eq!(m["total_runs"], 6);
            assert_eq!(m["runs"].as_array().unwrap().len(), (6 + n - 1 - i) / n, "{m}");
        }
        let merged = dir.join(format!("n{n}/merged"));
        let mut args = vec!["merge".to_string()];
        args.extend(shards.iter().map(|d| d.display().to_string()));
        args.extend(["--out".into(), merged.display().to_string(), "-q".into()]);
        let a: Vec<&str> = args.iter().map(String::as_str).collect();
        sweep_ok(&a);
        for file in files {
            let bytes = |d: &Path| std::fs::read(d.join(file)).unwrap_or_else(|e| panic!("{file}: {e}"));
            assert!(bytes(&full) == bytes(&merged), "n = {n}: {file} differs");
        }
    }
    // a retried shard runs nothing again
    let out = sweep_ok(&[
        &f,
        "--shard",
        "1/2",
        "--out",
        dir.join("n2/shard-1").to_str().unwrap(),
        "-q",
    ]);
    assert!(out.contains("resumed 3, ran 0"), "{out}");
    let merge = |dirs: &[&str]| {
        let mut a = vec!["merge"];
        a.extend_from_slice(dirs);
        a.extend(["--out", "/nonexistent/never", "-q"]);
        sweep(&a)
    };
    let s0 = dir.join("n2/shard-0").display().to_string();
    let s1 = dir.join("n2/shard-1").display().to_string();
    // a shard missing: exit 1, naming the missing runs
    let out = merge(&[&s0]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("3 of 6 runs are in no shard's results") && err.contains("-s2"),
        "{err}"
    );
    // the same shard twice: exit 2
    let out = merge(&[&s0, &s0, &s1]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("each run must be merged once"), "{err}");
    // the sweep file changed since: another grid, exit 2
    std::fs::write(&f, read(Path::new(&f)).replace("[0.0, 0.3]", "[0.0, 0.4]")).unwrap();
    let out = merge(&[&s0, &s1]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("grid hash"), "{err}");
    // bad shards are refused before anything runs
    for bad in ["2/2", "1/0", "x"] {
        let out = sweep(&[&f, "--shard", bad, "--out", dir.join("bad").to_str().unwrap()]);
        assert_eq!(out.status.code(), Some(2), "{bad}");
    }
    let out = swarm()
        .args([
            "sweep",
            &f,
            "--shard",
            "env",
            "--out",
            dir.join("bad").to_str().unwrap(),
        ])
        .env_remove("SLURM_ARRAY_TASK_ID")
        .env_remove("JOB_COMPLETION_INDEX")
        .stdin(Stdio::null())
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("SLURM_ARRAY_TASK_ID"));
    // a Slurm job array's task
    let d = dir.join("slurm");
    let out = swarm()
        .args(["sweep", &f, "--shard", "env", "--out", d.to_str().unwrap(), "-q"])
        .env("SLURM_ARRAY_TASK_ID", "2")
        .env("SLURM_ARRAY_TASK_MIN", "1")
        .env("SLURM_ARRAY_TASK_COUNT", "3")
        .stdin(Stdio::null())
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(d.join("manifest-1-of-3.json").is_file());
    assert!(!dir.join("bad").exists());
    let _ = std::fs::remove_dir_all(&dir);
}

/// scripts/slurm/: the job-array script run as Slurm would run its tasks (the array
/// variables set by hand), then the merge script: the results of the unsharded sweep.
#[test]
fn the_slurm_scripts_shard_and_merge_a_sweep() {
    let dir = out_dir("sweep-slurm");
    let f = sweep_file(
        &dir,
        "slurm",
        "seeds = 2\nin_process = true\n[[parameters]]\npath = \"radio.ugv_to_ugv.loss\"\nvalues = [0.0, 0.2]",
    );
    let full = dir.join("full");
    sweep_ok(&[&f, "--out", full.to_str().unwrap(), "-q"]);
    let out = dir.join("array");
    let script = |name: &str| repo().join("scripts/slurm").join(name);
    for task in 1..=3 {
        let st = std::process::Command::new("bash")
            .arg(script("sweep-array.sbatch"))
            .args([f.as_str(), out.to_str().unwrap()])
            .env("SWARM", env!("CARGO_BIN_EXE_swarm"))
            .env("SLURM_ARRAY_TASK_ID", task.to_string())
            .env("SLURM_ARRAY_TASK_MIN", "1")
            .env("SLURM_ARRAY_TASK_COUNT", "3")
            .env("SLURM_CPUS_PER_TASK", "1")
            .stdin(Stdio::null())
            .status()
            .unwrap();
        assert!(st.success(), "task {task}");
    }
    let st = std::process::Command::new("bash")
        .arg(script("merge.sbatch"))
        .arg(&out)
        .env("SWARM", env!("CARGO_BIN_EXE_swarm"))
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .status()
        .unwrap();
    assert!(st.success());
    assert_eq!(read(&full.join("results.csv")), read(&out.join("results.csv")));
    let _ = std::fs::remove_dir_all(&dir);
}
