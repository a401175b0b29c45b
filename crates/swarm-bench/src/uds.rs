//! The other baseline: a Unix-domain stream socket ping-pong between this process and a
//! child, with the same sizes as the iceoryx2 ones (384 bytes out, 64 bytes back),
//! blocking reads on both sides.

use crate::bare::BareResult;
use crate::common::{since, spawn_on, Hist, Procs};
use anyhow::{Context, Result};
use std::io::{Read, Write};
use std::os::unix::net::{UnixListener, UnixStream};
use std::time::Instant;
use swarm_ipc::clock::mono_ns;

const PING: usize = 384;
const PONG: usize = 64;

pub fn pingpong(iters: u64, warmup: u64, child_cpu: Option<usize>) -> Result<BareResult> {
    let mut procs = Procs::new();
    let path = std::env::temp_dir().join(format!("{}uds.sock", procs.prefix));
    let _ = std::fs::remove_file(&path);
    let listener = UnixListener::bind(&path).with_context(|| format!("bind {}", path.display()))?;
    let exe = std::env::current_exe()?;
    let t0 = Instant::now();
    procs.kids.push(spawn_on(
        &exe,
        &["uds-child".into(), path.display().to_string()],
        &[],
        child_cpu,
    )?);
    let (mut s, _) = listener.accept().context("accept")?;
    let startup_s = t0.elapsed().as_secs_f64();
    let _ = std::fs::remove_file(&path);
    let mut ping = [0u8; PING];
    let mut pong = [0u8; PONG];
    let mut rt = Hist::new()?;
    let mut to_child = Hist::new()?;
    let mut to_world = Hist::new()?;
    let mut start = Instant::now();
    for i in 0..warmup + iters {
        if i == warmup {
            start = Instant::now();
        }
        let sent = mono_ns();
        ping[..8].copy_from_slice(&sent.to_le_bytes());
        s.write_all(&ping)?;
        s.read_exact(&mut pong)?;
        let now = mono_ns();
        if i >= warmup {
            let mut b = [0u8; 8];
            b.copy_from_slice(&pong[..8]);
            let child_ns = u64::from_le_bytes(b);
            rt.record_ns(since(now, sent));
            to_child.record_ns(since(child_ns, sent));
            to_world.record_ns(since(now, child_ns));
        }
    }
    let wall = start.elapsed().as_secs_f64();
    drop(s);
    procs.finish(std::time::Duration::from_secs(5));
    Ok(BareResult {
        n: 1,
        // (a datagram each way, as the events)
        wake: crate::bare::BareWake::Events,
        ticks: iters,
        ticks_per_s: iters as f64 / wall,
        tick: rt.pcts(),
        to_child: to_child.pcts(),
        to_world: to_world.pcts(),
        startup_s,
        child_timeouts: 0,
        raw: vec![rt, to_child, to_world],
    })
}

/// The child: answer each 384-byte message with 64 bytes holding its own stamp, until EOF.
pub fn child(path: &str) -> Result<()> {
    let mut s = UnixStream::connect(path).with_context(|| format!("connect {path}"))?;
    let mut ping = [0u8; PING];
    let mut pong = [0u8; PONG];
    loop {
        if s.read_exact(&mut ping).is_err() {
            return Ok(());
        }
        pong[..8].copy_from_slice(&mono_ns().to_le_bytes());
        s.write_all(&pong)?;
    }
}
