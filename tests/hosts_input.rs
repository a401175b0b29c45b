//! `swarm run --hosts FILE` and `swarm agent` refuse bad input with exit status 2 and a
//! message naming what is wrong and where, before anything runs — with or without the
//! multi-host feature built in (without it, a good hosts file and `swarm agent` say how
//! to build it). The hosts themselves are tested in tests/hosts.rs (`--features hosts`).

mod common;

use common::*;
use std::process::Stdio;

fn run_with_hosts(name: &str, hosts_toml: &str, scenario: &str) -> (i32, String, std::path::PathBuf) {
    let dir = out_dir(name);
    std::fs::create_dir_all(&dir).unwrap();
    let hosts = dir.join("hosts.toml");
    std::fs::write(&hosts, hosts_toml).unwrap();
    let run = dir.join("run");
    let out = swarm()
        .args([
            "run",
            scenario,
            "--hosts",
            hosts.to_str().unwrap(),
            "--out",
            run.to_str().unwrap(),
            "-q",
        ])
        .stdin(Stdio::null())
        .output()
        .unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stderr).into_owned(),
        run,
    )
}

#[test]
fn a_bad_hosts_file_names_file_line_and_field_and_nothing_runs() {
    let scenario = thesis("kinematic-5");
    let cases = [
        (
            "[[hosts]]\nname = \"b\"\nendpoint = \"udp/10.0.0.2:7447\"\nvehicles = [\"ugv-3\"]\n",
            ":3:",
            "hosts[0].endpoint",
        ),
        (
            "[[hosts]]\nname = \"b\"\nendpoint = \"tcp/10.0.0.2:7447\"\nvehicles = [\"ugv-7\"]\n",
            ":4:",
            "hosts[0].vehicles",
        ),
        (
            "lease_s = inf\n[[hosts]]\nname = \"b\"\nendpoint = \"tcp/a:1\"\nvehicles = [\"ugv-0\"]\n",
            ":1:",
            "lease_s",
        ),
    ];
    for (k, (text, line, field)) in cases.iter().enumerate() {
        let (code, stderr, run) = run_with_hosts(&format!("hosts-bad-{k}"), text, scenario.to_str().unwrap());
        assert_eq!(code, 2, "{text}: {stderr}");
        assert!(stderr.contains(&format!("hosts.toml{line}")), "{text}: {stderr}");
        assert!(stderr.contains(&format!("`{field}`")), "{text}: {stderr}");
        assert!(!run.exists(), "a run directory was made for invalid input");
    }
    // a second copy of a vehicle, and an unknown key
    let (code, stderr, _) = run_with_hosts(
        "hosts-bad-twice",
        "[[hosts]]\nname = \"b\"\nendpoint = \"tcp/a:1\"\nvehicles = [\"ugv-0\"]\n[[hosts]]\nname = \"c\"\nendpoint = \"tcp/a:2\"\nvehicles = [\"ugv-0\"]\n",
        scenario.to_str().unwrap(),
    );
    assert_eq!(code, 2, "{stderr}");
    assert!(stderr.contains("placed twice"), "{stderr}");
    let (code, stderr, _) = run_with_hosts(
        "hosts-bad-key",
        "[[hosts]]\nname = \"b\"\nendpoint = \"tcp/a:1\"\nvehicles = [\"ugv-0\"]\nport = 3\n",
        scenario.to_str().unwrap(),
    );
    assert_eq!(code, 2, "{stderr}");
    assert!(stderr.contains("port"), "{stderr}");
}

#[test]
fn a_user_controller_is_never_placed_on_an_agent() {
    // the scenario's controller is .venv/bin/python, which must exist to be valid
    let _ = python();
    let (code, stderr, run) = run_with_hosts(
        "hosts-user-controller",
        "[[hosts]]\nname = \"b\"\nendpoint = \"tcp/127.0.0.1:1\"\nvehicles = [\"ugv-1\"]\n",
        "configs/controllers/python-goto-slot.toml",
    );
    assert_eq!(code, 2, "{stderr}");
    assert!(
        stderr.contains("ugv-1 is placed on host b but runs the user controller"),
        "{stderr}"
    );
    assert!(!run.exists());
}

#[cfg(not(feature = "hosts"))]
#[test]
fn without_the_hosts_feature_hosts_and_agent_say_how_to_build_it() {
    let (code, stderr, run) = run_with_hosts(
        "hosts-no-feature",
        "[[hosts]]\nname = \"b\"\nendpoint = \"tcp/127.0.0.1:7447\"\nvehicles = [\"ugv-1\"]\n",
        thesis("kinematic-5").to_str().unwrap(),
    );
    assert_eq!(code, 2, "{stderr}");
    assert!(stderr.contains("--features hosts"), "{stderr}");
    assert!(!run.exists());
    let out = swarm()
        .args(["agent", "--name", "b", "--listen", "tcp/127.0.0.1:7447"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--features hosts"));
}

#[cfg(feature = "hosts")]
#[test]
fn an_agent_refuses_bad_options() {
    for args in [
        ["--name", "B!", "--listen", "tcp/127.0.0.1:7447"],
        ["--name", "b", "--listen", "udp/127.0.0.1:7447"],
        ["--name", "b", "--listen", "tcp/127.0.0.1:0"],
    ] {
        let out = swarm().arg("agent").args(args).output().unwrap();
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        assert!(
            String::from_utf8_lossy(&out.stderr).contains("invalid input"),
            "{args:?}"
        );
    }
}
