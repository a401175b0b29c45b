//! [`Recorder`]: an [`Observer`] of the stepper that writes `run.mcap` as the run goes.
//!
//! The world's thread only copies what a tick has to record (a few rows, the inputs and
//! answers, the radio's copies) into jobs, handed over in batches to a writer thread of
//! its own, which encodes them as JSON, compresses (zstd, in that thread:
//! `compression_threads(0)`) and writes them: the world's loop, the critical path of a
//! lockstep run, does no encoding and no compression. The file is `run.mcap.part`
//! until [`Recorder::finish`] (or a drop, on a failure) writes its summary and renames
//! it, so that a run that fails still leaves a readable recording of what it did.

use crate::live::{ChannelInfo, LiveView};
use crate::schema::{
    self, rgba, Arrow, Color, CopyRec, Cylinder, DeliveredRec, Entity, FormationRec, FrameTransform, FrameTransforms,
    InputRec, KeyValue, Label, Level, Line, Log, OutputRec, Pose, Quat, SceneUpdate, Solid, StateRec, Time, V3,
};
use crate::RecordError;
use mcap::records::MessageHeader;
use std::borrow::Cow;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::mpsc::{sync_channel, SyncSender};
use std::sync::mpsc::{Receiver, Sender};
use std::thread::JoinHandle;
use swarm_controller::{VehicleInput, VehicleOutput};
use swarm_model::radio::Phase;
use swarm_model::VehicleId;
use swarm_scenario::Scenario;
use swarm_world::faults::Action;
use swarm_world::radio::CopyRecord;
use swarm_world::stepper::Observer;
use swarm_world::{Tick, TrajectoryRow, World};

/// The recording's file name in a run directory.
pub const RECORDING_FILE: &str = "run.mcap";

/// A vehicle's trail in the scene is one entity per this many samples (at
/// trajectory.csv's rate), each sent once and kept: the scene's size per tick stays the
/// same however long the run.
const TRAIL_SEGMENT: usize = 10;

/// The world's thread hands its jobs to the writer thread once there are this many, or
/// after [`FLUSH_TICKS`] ticks (one wake-up of the writer per batch, not per tick; a live
/// view lags by at most that much).
const FLUSH_JOBS: usize = 512;
const FLUSH_TICKS: u32 = 25;

/// The writer closes its chunk (zstd, indexed) every this much sim time (ns), so that the
/// file on disk holds every whole second recorded even if the world dies.
const CHUNK_EVERY_NS: u64 = 1_000_000_000;

/// The static scene (T, the circle, the obstacles) is sent again this often, so that a
/// viewer that seeks sees it (ns of sim time).
const STATIC_EVERY_NS: u64 = 1_000_000_000;

/// A message for the writer thread: its bytes are `bytes[start..end]` of its batch.
struct Rec {
    channel: u16,
    sequence: u32,
    log_time: u64,
    start: usize,
    end: usize,
}

/// One tick's messages, their bytes in one buffer (which the writer thread hands back
/// for reuse: no allocation per message, none freed across threads).
#[derive(Default)]
struct Batch {
    bytes: Vec<u8>,
    recs: Vec<Rec>,
}

/// How much a recording holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Detail {
    /// What a viewer and `swarm plot` need, at trajectory.csv's rate: the scene, frames,
    /// every vehicle's state, the formation figures, the radio's counters, the log
    /// (`swarm run`'s default).
    View,
    /// Also every input each controller got and every answer it gave, each tick (what
    /// `swarm replay` needs), and every radio copy sent, dropped and delivered
    /// (`swarm run --record`).
    Full,
}

impl Detail {
    pub fn name(self) -> &'static str {
        match self {
            Detail::View => "view",
            Detail::Full => "full",
        }
    }
    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "view" => Some(Detail::View),
            "full" => Some(Detail::Full),
            _ => None,
        }
    }
}

/// What the world's thread hands to the writer thread.
enum Job {
    Sample(Box<Snapshot>),
    Log {
        t_s: f64,
        level: Level,
        name: String,
        message: String,
    },
    Input {
        i: usize,
        rebuilt: bool,
        input: VehicleInput,
    },
    Output {
        i: usize,
        tick: u64,
        t_s: f64,
        out: VehicleOutput,
    },
    Radio(Vec<CopyRecord>),
}

/// The world at a sampling tick, as the scene, frames, states, formation and radio
/// channels record it.
struct Snapshot {
    t_s: f64,
    rows: Vec<TrajectoryRow>,
    uav_att: [f64; 3],
    formation: FormationRec,
    links: BTreeMap<String, swarm_world::radio::LinkStats>,
}

/// The writer thread's encoder: jobs in, JSON messages (into its batch) out.
struct Encoder {
    ch: Channels,
    seq: BTreeMap<u16, u32>,
    batch: Batch,
    names: Vec<String>,
    /// Per vehicle: the points of its current trail segment, and how many segments sent.
    trails: Vec<(Vec<V3>, usize)>,
    trail_ids: Vec<String>,
    s: Scenario,
    last_static_ns: Option<u64>,
}

/// The channels of a recording; `per_vehicle[i]` = (state, input, output) of vehicle `i`
/// (input and output 0 = not recorded, as `sent`, `dropped` and `delivered`).
struct Channels {
    scene: u16,
    tf: u16,
    log: u16,
    formation: u16,
    stats: u16,
    sent: u16,
    dropped: u16,
    delivered: u16,
    per_vehicle: Vec<[u16; 3]>,
}

type Mcap = mcap::Writer<BufWriter<File>>;

/// Writes `run.mcap` from the stepper's calls (see the module doc).
pub struct Recorder {
    tx: Option<SyncSender<Vec<Job>>>,
    spent: Receiver<Vec<Job>>,
    thread: Option<JoinHandle<Result<(), RecordError>>>,
    jobs: Vec<Job>,
    names: Vec<String>,
    rebuild: Vec<bool>,
    phases: Vec<Option<Phase>>,
    events_seen: usize,
    part: PathBuf,
    path: PathBuf,
    finished: bool,
    detail: Detail,
    /// Ticks since the jobs were last handed over.
    ticks_held: u32,
    /// What the supervisor did to the processes (`swarm_supervisor::child::note_line`).
    notes: Option<Receiver<(VehicleId, String)>>,
}

fn ns(t_s: f64) -> u64 {
    if t_s.is_finite() && t_s > 0.0 {
        (t_s * 1e9).round() as u64
    } else {
        0
    }
}

fn mcap_err(path: &Path) -> impl Fn(mcap::McapError) -> RecordError + '_ {
    move |e| {
        // (mcap's I/O error says only "I/O error from writing…": its source says which)
        let mut message = e.to_string();
        let mut source = std::error::Error::source(&e);
        while let Some(s) = source {
            message = format!("{message}: {s}");
            source = s.source();
        }
        RecordError::Mcap {
            path: path.to_path_buf(),
            message,
        }
    }
}

impl Recorder {
    /// Starts `dir/run.mcap` for scenario `s` run in `mode` (`in-process`, `lockstep`,
    /// `realtime`): the metadata record, `scenario.toml` attached, every channel.
    pub fn create(dir: &Path, s: &Scenario, mode: &str, detail: Detail) -> Result<Self, RecordError> {
        Self::create_with_live_view(dir, s, mode, detail, None).map(|(r, _)| r)
    }

    /// [`Recorder::create`], and with `live_view` (an address `host:port`) also serves the
    /// recording's channels to Foxglove as the run goes; returns the address it listens
    /// on.
    /// Nothing is left behind where it fails (a full disk, a live view's address in use).
    pub fn create_with_live_view(
        dir: &Path,
        s: &Scenario,
        mode: &str,
        detail: Detail,
        live_view: Option<&str>,
    ) -> Result<(Self, Option<String>), RecordError> {
        let started = Self::start(dir, s, mode, detail, live_view);
        if started.is_err() {
            let _ = std::fs::remove_file(dir.join(format!("{RECORDING_FILE}.part")));
        }
        started
    }

    fn start(
        dir: &Path,
        s: &Scenario,
        mode: &str,
        detail: Detail,
        live_view: Option<&str>,
    ) -> Result<(Self, Option<String>), RecordError> {
        let path = dir.join(RECORDING_FILE);
        let part = dir.join(format!("{RECORDING_FILE}.part"));
        for p in [&path, &part] {
            if p.exists() {
                std::fs::remove_file(p).map_err(|e| RecordError::Io {
                    path: p.clone(),
                    source: e,
                })?;
            }
        }
        let (w, ch, infos) = open_mcap(&part, s, mode, detail)?;
        let live = match live_view {
            Some(addr) => Some(LiveView::start(addr, &infos)?),
            None => None,
        };
        let live_addr = live.as_ref().map(LiveView::addr);
        let n = s.ugvs.len() + 1;
        let names: Vec<String> = (0..n as u16).map(|i| VehicleId::from_index(i).name()).collect();
        let mut enc = Encoder {
            ch,
            seq: BTreeMap::new(),
            batch: Batch::default(),
            trail_ids: names.iter().map(|n| format!("{n}/trail")).collect(),
            names: names.clone(),
            trails: vec![(Vec::new(), 0); n],
            s: s.clone(),
            last_static_ns: None,
        };
        let (tx, rx) = sync_channel::<Vec<Job>>(64);
        let (spent_tx, spent) = std::sync::mpsc::channel::<Vec<Job>>();
        let thread_part = part.clone();
        let thread_path = path.clone();
        let thread = std::thread::Builder::new()
            .name("recorder".into())
            .spawn(move || -> Result<(), RecordError> {
                // a recording that could not be written (a full disk) is no recording:
                // the error names the file, and no part of it is left behind
                idle_priority();
                let written = write_batches(w, &mut enc, rx, spent_tx, live.as_ref(), &thread_part, &thread_path);
                if written.is_err() {
                    let _ = std::fs::remove_file(&thread_part);
                }
                written
            })
            .map_err(|e| RecordError::Io {
                path: part.clone(),
                source: e,
            })?;
        Ok((
            Self {
                tx: Some(tx),
                spent,
                thread: Some(thread),
                jobs: Vec::new(),
                names,
                rebuild: vec![false; n],
                phases: vec![None; n],
                events_seen: 0,
                part,
                path,
                finished: false,
                detail,
                ticks_held: 0,
                notes: None,
            },
            live_addr,
        ))
    }

    /// Logs what arrives on `notes` (the supervisor's account of the processes: started,
    /// signalled, restarted, exited) at the sim time it is taken, as `foxglove.Log` lines
    /// named after the vehicle and starting `supervisor:`.
    pub fn set_notes(&mut self, notes: Receiver<(VehicleId, String)>) {
        self.notes = Some(notes);
    }

    fn take_notes(&mut self, t_s: f64) {
        let Some(rx) = &self.notes else { return };
        let got: Vec<_> = rx.try_iter().collect();
        for (id, text) in got {
            self.log(t_s, Level::Info, &id.name(), &format!("supervisor: {text}"));
        }
    }

    fn send_batch(&mut self) {
        self.ticks_held = 0;
        if self.jobs.is_empty() {
            return;
        }
        let next = self.spent.try_recv().unwrap_or_default();
        let jobs = std::mem::replace(&mut self.jobs, next);
        if let Some(tx) = &self.tx {
            if tx.send(jobs).is_err() {
                // the writer thread stopped on an error: finish() reports it
                self.tx = None;
            }
        }
    }

    /// Writes what is left, the summary, and renames the file to `run.mcap`.
    pub fn finish(mut self) -> Result<PathBuf, RecordError> {
        self.close().map(|()| self.path.clone())
    }

    fn close(&mut self) -> Result<(), RecordError> {
        if self.finished {
            return Ok(());
        }
        self.finished = true;
        self.send_batch();
        self.tx = None;
        match self.thread.take().map(JoinHandle::join) {
            Some(Ok(r)) => r,
            Some(Err(_)) => Err(RecordError::Mcap {
                path: self.part.clone(),
                message: "the recorder's thread panicked".into(),
            }),
            None => Ok(()),
        }
    }

    fn log(&mut self, t_s: f64, level: Level, name: &str, message: &str) {
        self.jobs.push(Job::Log {
            t_s,
            level,
            name: name.to_string(),
            message: message.to_string(),
        });
    }

    fn sample(&mut self, world: &World) {
        let mut rows = Vec::with_capacity(world.n_vehicles());
        world.rows_now(&mut rows);
        let (uav, _) = world.uav();
        let f = world.formation();
        let t = world.t_s();
        self.jobs.push(Job::Sample(Box::new(Snapshot {
            t_s: t,
            rows,
            uav_att: [uav.att.x, uav.att.y, uav.att.z],
            formation: FormationRec {
                t_s: t,
                radius_error_max_m: f.radius_error_max_m,
                spacing_error_max_deg: f.spacing_error_max_deg,
                heading_error_max_deg: f.heading_error_max_deg,
                uav_hover_error_m: f.uav_hover_error_m,
                uav_speed_mps: f.uav_speed_mps,
                all_parked: f.all_parked,
                ok: f.ok,
            },
            links: world.link_stats(),
        })));
    }

    fn events(&mut self, world: &World) {
        let events = world.events();
        if events.len() > self.events_seen {
            let new: Vec<_> = events[self.events_seen..].to_vec();
            self.events_seen = events.len();
            for e in new {
                let level = if e.event.starts_with("rejected") || e.event.contains("fail") {
                    Level::Error
                } else {
                    Level::Warning
                };
                self.log(e.t_s, level, &e.vehicle, &e.event);
            }
        }
    }

    fn phase_changes(&mut self, world: &World) {
        let t = world.t_s();
        for i in 0..world.n_vehicles().min(self.phases.len()) {
            let now = world.phase(VehicleId::from_index(i as u16));
            if now.is_some() && self.phases[i] != now {
                let was = std::mem::replace(&mut self.phases[i], now);
                if let (Some(was), Some(now)) = (was, now) {
                    let name = self.names[i].clone();
                    self.log(t, Level::Info, &name, &format!("phase {} → {}", was.name(), now.name()));
                }
            }
        }
    }
}

impl Encoder {
    fn push(&mut self, channel: u16, t_s: f64, v: &impl serde::Serialize) {
        push(&mut self.batch, &mut self.seq, channel, t_s, v);
    }

    fn encode(&mut self, job: Job) {
        match job {
            Job::Sample(snap) => self.sample(&snap),
            Job::Log {
                t_s,
                level,
                name,
                message,
            } => {
                let v = Log {
                    timestamp: Time::from_ns(ns(t_s)),
                    level: level as u8,
                    message: &message,
                    name: &name,
                    file: "",
                    line: 0,
                };
                self.push(self.ch.log, t_s, &v);
            }
            Job::Input { i, rebuilt, input } => {
                let t = input.t_s;
                for d in &input.inbox {
                    let rec = DeliveredRec {
                        t_s: t,
                        sender: Cow::Borrowed(self.names.get(d.sender as usize).map_or("?", String::as_str)),
                        recipient: Cow::Borrowed(self.names.get(i).map_or("?", String::as_str)),
                        kind: Cow::Borrowed(schema::payload_kind(&d.payload)),
                        sent_s: d.sent_s,
                        delivered_s: d.delivered_s,
                    };
                    push(&mut self.batch, &mut self.seq, self.ch.delivered, t, &rec);
                }
                if let Some(c) = self.ch.per_vehicle.get(i).map(|c| c[1]) {
                    self.push(c, t, &InputRec::new(&input, rebuilt));
                }
            }
            Job::Output { i, tick, t_s, out } => {
                if let Some(c) = self.ch.per_vehicle.get(i).map(|c| c[2]) {
                    self.push(c, t_s, &OutputRec::new(tick, t_s, &out));
                }
            }
            Job::Radio(copies) => {
                for c in &copies {
                    let name = |v: u16| Cow::Borrowed(self.names.get(v as usize).map_or("?", String::as_str));
                    let rec = CopyRec {
                        t_s: c.sent_s,
                        link: Cow::Borrowed(c.class.name()),
                        sender: name(c.sender),
                        recipient: name(c.recipient),
                        kind: Cow::Borrowed(schema::payload_kind(&c.payload)),
                        dropped: c.dropped.map(Cow::Borrowed),
                        delivered_s: (c.dropped.is_none()).then_some(c.delivered_s),
                        copies: c.copies,
                    };
                    push(&mut self.batch, &mut self.seq, self.ch.sent, c.sent_s, &rec);
                    if c.dropped.is_some() {
                        push(&mut self.batch, &mut self.seq, self.ch.dropped, c.sent_s, &rec);
                    }
                }
            }
        }
    }

    fn sample(&mut self, snap: &Snapshot) {
        let t = snap.t_s;
        let t_ns = ns(t);
        let rows = &snap.rows;
        let uav_att = snap.uav_att;
        let ugv_d = 2.0 * self.s.ugv.body.radius_m;
        let uav_d = 2.0 * self.s.uav.body.arm_m;
        let mut poses = Vec::with_capacity(rows.len());
        for r in rows.iter() {
            let i = r.id.index() as usize;
            let (roll, pitch, yaw) = if r.id == VehicleId::Uav {
                (uav_att[0], uav_att[1], uav_att[2])
            } else {
                (0.0, 0.0, r.heading_rad)
            };
            let p = [r.pos.x, r.pos.y, r.pos.z];
            let st = StateRec {
                t_s: t,
                pos_m: p,
                roll_rad: roll,
                pitch_rad: pitch,
                yaw_rad: yaw,
                speed_mps: r.speed_mps,
                turn_radps: r.turn_radps,
                phase: r.phase.map(|ph| ph.name().to_string()),
                alive: r.alive,
            };
            if let Some(c) = self.ch.per_vehicle.get(i).map(|c| c[0]) {
                self.push(c, t, &st);
            }
            poses.push((i, p, Quat::from_euler(roll, pitch, yaw), yaw));
        }
        // trails: a segment is sent once it is full, and kept
        let mut segments: Vec<(usize, usize, Vec<V3>)> = Vec::new();
        for &(i, p, _, _) in &poses {
            let (pts, sent) = &mut self.trails[i];
            pts.push(p.into());
            if pts.len() > TRAIL_SEGMENT {
                let last = pts[pts.len() - 1];
                segments.push((i, *sent, std::mem::replace(pts, vec![last])));
                *sent += 1;
            }
        }
        let segment_ids: Vec<String> = segments
            .iter()
            .map(|(i, k, _)| format!("{}/{k}", self.trail_ids[*i]))
            .collect();
        let mut entities = Vec::with_capacity(poses.len() + segments.len() + 1);
        let transforms: Vec<FrameTransform<'_>> = poses
            .iter()
            .map(|&(i, p, q, _)| FrameTransform {
                timestamp: Time::from_ns(t_ns),
                parent_frame_id: "world",
                child_frame_id: &self.names[i],
                translation: p.into(),
                rotation: q,
            })
            .collect();
        for (&(i, p, q, yaw), r) in poses.iter().zip(rows.iter()) {
            entities.push(vehicle_entity(&self.names[i], i, t_ns, (p, q, yaw), r, (ugv_d, uav_d)));
        }
        for ((i, _, pts), id) in segments.iter().zip(&segment_ids) {
            let mut e = Entity::new(t_ns, id);
            let c = if *i == 0 {
                rgba(0.85, 0.2, 0.15, 0.6)
            } else {
                rgba(0.15, 0.45, 0.85, 0.6)
            };
            e.lines.push(trail_line(pts, c, 0.03));
            entities.push(e);
        }
        let circle: Vec<V3>;
        if self.last_static_ns.is_none_or(|last| t_ns >= last + STATIC_EVERY_NS) {
            self.last_static_ns = Some(t_ns);
            circle = target_circle(&self.s.target);
            entities.push(arena_entity(&self.s, t_ns, &circle));
        }
        push(
            &mut self.batch,
            &mut self.seq,
            self.ch.scene,
            t,
            &SceneUpdate {
                deletions: [],
                entities: &entities,
            },
        );
        push(
            &mut self.batch,
            &mut self.seq,
            self.ch.tf,
            t,
            &FrameTransforms {
                transforms: &transforms,
            },
        );
        drop(entities);
        drop(transforms);
        self.push(self.ch.formation, t, &snap.formation);
        let stats = schema::RadioStatsRec {
            t_s: t,
            links: snap.links.clone(),
        };
        self.push(self.ch.stats, t, &stats);
    }
}

impl Drop for Recorder {
    fn drop(&mut self) {
        if let Err(e) = self.close() {
            eprintln!("swarm: the recording is incomplete: {e}");
        }
    }
}

impl Observer for Recorder {
    fn rows(&mut self, _rows: &[TrajectoryRow]) -> std::io::Result<()> {
        Ok(())
    }
    fn started(&mut self, world: &World) {
        self.phase_changes(world);
        self.sample(world);
        self.send_batch();
    }
    fn records(&self) -> bool {
        self.detail == Detail::Full
    }
    fn actions(&mut self, actions: &[(VehicleId, Action)]) {
        for (id, a) in actions {
            if *a == Action::Restart {
                if let Some(r) = self.rebuild.get_mut(id.index() as usize) {
                    *r = true;
                }
            }
        }
    }
    fn exchanged(&mut self, tick: &Tick<'_>, answers: &[Option<VehicleOutput>]) {
        let t = tick.t_s();
        for i in 0..tick.n_vehicles() {
            let id = VehicleId::from_index(i as u16);
            if let Some(input) = tick.input(id) {
                let rebuilt = self.rebuild.get_mut(i).map(std::mem::take).unwrap_or(false);
                self.jobs.push(Job::Input { i, rebuilt, input });
            }
            if let Some(Some(a)) = answers.get(i) {
                self.jobs.push(Job::Output {
                    i,
                    tick: tick.tick(),
                    t_s: t,
                    out: a.clone(),
                });
            }
        }
    }
    fn radio(&mut self, copies: &[CopyRecord]) {
        if !copies.is_empty() {
            self.jobs.push(Job::Radio(copies.to_vec()));
        }
    }
    fn tick(&mut self, world: &World) {
        self.take_notes(world.t_s());
        self.events(world);
        self.phase_changes(world);
        if world.is_sampling_tick() {
            self.sample(world);
        }
        self.ticks_held += 1;
        if self.jobs.len() >= FLUSH_JOBS || self.ticks_held >= FLUSH_TICKS {
            self.send_batch();
        }
    }
}

/// Puts the calling thread (the writer) under SCHED_IDLE: it runs on what the run's
/// processes leave of the cores, never in their way (a lockstep tick is a chain of
/// wake-ups; a writer that takes a core from a vehicle about to answer delays the whole
/// tick). Under a full load it runs slowly and the world waits on its queue: the
/// recording is never dropped. Best effort: where the policy cannot be set, it stays
/// as it is.
fn idle_priority() {
    #[cfg(target_os = "linux")]
    {
        let param = libc::sched_param { sched_priority: 0 };
        // SAFETY: sched_setscheduler on the calling thread (pid 0) with a valid policy and
        // a parameter struct that lives across the call; it changes no memory of ours.
        let _ = unsafe { libc::sched_setscheduler(0, libc::SCHED_IDLE, &param) };
    }
}

/// The scene entity of vehicle `i` at `pose` (position, attitude, yaw): the UAV a red
/// disc, a UGV a blue cylinder (grey when dead), with its heading, name and phase.
/// `sizes`: a UGV's and the UAV's diameters.
fn vehicle_entity<'a>(
    name: &'a str,
    i: usize,
    t_ns: u64,
    pose: ([f64; 3], Quat, f64),
    r: &TrajectoryRow,
    sizes: (f64, f64),
) -> Entity<'a> {
    let (p, q, yaw) = pose;
    let (ugv_d, uav_d) = sizes;
    let mut e = Entity::new(t_ns, name);
    let color = if i == 0 {
        rgba(0.85, 0.2, 0.15, 1.0)
    } else if r.alive {
        rgba(0.15, 0.45, 0.85, 1.0)
    } else {
        rgba(0.4, 0.4, 0.4, 1.0)
    };
    if i == 0 {
        e.spheres.push(Solid {
            pose: Pose::at(p, q),
            size: V3 {
                x: uav_d,
                y: uav_d,
                z: uav_d * 0.3,
            },
            color,
        });
    } else {
        e.cylinders.push(Cylinder {
            pose: Pose::at([p[0], p[1], 0.1], q),
            size: V3 {
                x: ugv_d,
                y: ugv_d,
                z: 0.2,
            },
            bottom_scale: 1.0,
            top_scale: 1.0,
            color,
        });
    }
    e.arrows.push(Arrow {
        pose: Pose::at([p[0], p[1], p[2] + 0.25], Quat::from_euler(0.0, 0.0, yaw)),
        shaft_length: 0.4,
        shaft_diameter: 0.05,
        head_length: 0.15,
        head_diameter: 0.12,
        color: rgba(1.0, 0.8, 0.1, 1.0),
    });
    e.texts.push(Label {
        pose: Pose::at([p[0], p[1], p[2] + 0.6], Quat::IDENTITY),
        billboard: true,
        font_size: 14.0,
        scale_invariant: true,
        color: rgba(1.0, 1.0, 1.0, 1.0),
        text: name,
    });
    e.metadata.push(KeyValue {
        key: "phase",
        value: r.phase.map(|ph| ph.name()).unwrap_or("-"),
    });
    e
}

/// The target circle (radius d_T around T), as 97 points.
fn target_circle(tg: &swarm_scenario::TargetConfig) -> Vec<V3> {
    (0..=96)
        .map(|k| {
            let a = std::f64::consts::TAU * k as f64 / 96.0;
            V3 {
                x: tg.x_m + tg.d_t_m * a.cos(),
                y: tg.y_m + tg.d_t_m * a.sin(),
                z: 0.01,
            }
        })
        .collect()
}

/// The arena's entity: the target and its circle, the obstacles.
fn arena_entity<'a>(s: &Scenario, t_ns: u64, circle: &'a [V3]) -> Entity<'a> {
    let tg = &s.target;
    let mut e = Entity::new(t_ns, "arena");
    let green = rgba(0.1, 0.7, 0.2, 0.9);
    e.spheres.push(Solid {
        pose: Pose::at([tg.x_m, tg.y_m, 0.0], Quat::IDENTITY),
        size: V3 { x: 0.3, y: 0.3, z: 0.3 },
        color: green,
    });
    e.texts.push(Label {
        pose: Pose::at([tg.x_m, tg.y_m, 0.5], Quat::IDENTITY),
        billboard: true,
        font_size: 14.0,
        scale_invariant: true,
        color: green,
        text: "T",
    });
    e.lines.push(trail_line(circle, green, 0.04));
    for o in &s.obstacles {
        e.cylinders.push(Cylinder {
            pose: Pose::at([o.x_m, o.y_m, 0.25], Quat::IDENTITY),
            size: V3 {
                x: 2.0 * o.radius_m,
                y: 2.0 * o.radius_m,
                z: 0.5,
            },
            bottom_scale: 1.0,
            top_scale: 1.0,
            color: rgba(0.45, 0.3, 0.2, 0.9),
        });
    }
    e
}

/// Creates `part` as an MCAP file (zstd chunks, indexed) for scenario `s` run in
/// `mode`: its metadata record, `scenario.toml` attached, every channel of `detail`.
fn open_mcap(
    part: &Path,
    s: &Scenario,
    mode: &str,
    detail: Detail,
) -> Result<(Mcap, Channels, Vec<ChannelInfo>), RecordError> {
    let file = File::create(part).map_err(|e| RecordError::Io {
        path: part.to_path_buf(),
        source: e,
    })?;
    let opts = mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .compression_level(1)
        .compression_threads(0)
        .chunk_size(Some(1 << 20))
        .library(format!("swarm {}", env!("CARGO_PKG_VERSION")));
    let mut w = opts.create(BufWriter::new(file)).map_err(mcap_err(part))?;
    let meta = BTreeMap::from([
        ("scenario".to_string(), s.name.clone()),
        ("seed".to_string(), s.seed.to_string()),
        ("mode".to_string(), mode.to_string()),
        ("model".to_string(), s.model.name().to_string()),
        ("n_ugvs".to_string(), s.ugvs.len().to_string()),
        ("dt_s".to_string(), format!("{}", s.time.dt_s())),
        ("version".to_string(), env!("CARGO_PKG_VERSION").to_string()),
        ("detail".to_string(), detail.name().to_string()),
        (
            "time".to_string(),
            "sim time: log_time = t_s × 1e9 ns from t = 0".to_string(),
        ),
    ]);
    w.write_metadata(&mcap::records::Metadata {
        name: "swarm".into(),
        metadata: meta,
    })
    .map_err(mcap_err(part))?;
    w.attach(&mcap::Attachment {
        log_time: 0,
        create_time: 0,
        name: "scenario.toml".into(),
        media_type: "application/toml".into(),
        data: std::borrow::Cow::Owned(s.to_toml().into_bytes()),
    })
    .map_err(mcap_err(part))?;
    let (ch, infos) = add_channels(&mut w, s, detail).map_err(mcap_err(part))?;
    Ok((w, ch, infos))
}

/// The writer thread: encodes each batch of jobs, writes its messages (and hands them
/// to the live view), closes a chunk every [`CHUNK_EVERY_NS`] of sim time (a world that
/// dies loses at most that much of its recording), and at the end writes the summary
/// and renames `part` to `path`.
fn write_batches(
    mut w: Mcap,
    enc: &mut Encoder,
    rx: Receiver<Vec<Job>>,
    spent_tx: Sender<Vec<Job>>,
    live: Option<&LiveView>,
    part: &Path,
    path: &Path,
) -> Result<(), RecordError> {
    let err = mcap_err(part);
    let mut chunk_end_ns = CHUNK_EVERY_NS;
    for mut jobs in rx {
        for job in jobs.drain(..) {
            enc.encode(job);
        }
        // (the recorder may be gone: then the vector is simply freed here)
        let _ = spent_tx.send(jobs);
        let batch = &mut enc.batch;
        for r in &batch.recs {
            let h = MessageHeader {
                channel_id: r.channel,
                sequence: r.sequence,
                log_time: r.log_time,
                publish_time: r.log_time,
            };
            let data = batch.bytes.get(r.start..r.end).unwrap_or(&[]);
            w.write_to_known_channel(&h, data).map_err(&err)?;
            if let Some(l) = live {
                l.log(r.channel, r.log_time, data);
            }
        }
        if let (Some(l), Some(last)) = (live, batch.recs.last()) {
            l.time(last.log_time);
        }
        if let Some(last) = batch.recs.last() {
            if last.log_time >= chunk_end_ns {
                w.flush().map_err(&err)?;
                chunk_end_ns = (last.log_time / CHUNK_EVERY_NS + 1) * CHUNK_EVERY_NS;
            }
        }
        batch.bytes.clear();
        batch.recs.clear();
    }
    w.finish().map_err(&err)?;
    drop(w);
    std::fs::rename(part, path).map_err(|e| RecordError::Io {
        path: path.to_path_buf(),
        source: e,
    })
}

/// Appends one message to `batch`.
fn push(batch: &mut Batch, seq: &mut BTreeMap<u16, u32>, channel: u16, t_s: f64, v: &impl serde::Serialize) {
    let counter = seq.entry(channel).or_insert(0);
    let sequence = *counter;
    *counter = counter.wrapping_add(1);
    let start = batch.bytes.len();
    // (plain data into a Vec: serialising cannot fail; a failure would leave it empty)
    if serde_json::to_writer(&mut batch.bytes, v).is_err() {
        batch.bytes.truncate(start);
    }
    batch.recs.push(Rec {
        channel,
        sequence,
        log_time: ns(t_s),
        start,
        end: batch.bytes.len(),
    });
}

fn trail_line(points: &[V3], color: Color, thickness: f64) -> Line<'_> {
    Line {
        kind: 0,
        pose: Pose::at([0.0; 3], Quat::IDENTITY),
        thickness,
        scale_invariant: false,
        points,
        color,
        colors: [],
        indices: [],
    }
}

fn add_channels(w: &mut Mcap, s: &Scenario, detail: Detail) -> Result<(Channels, Vec<ChannelInfo>), mcap::McapError> {
    let full = detail == Detail::Full;
    let mut schemas = BTreeMap::new();
    let mut infos = Vec::new();
    let none = BTreeMap::new();
    // each schema built and written once (a vehicle's channels share theirs: building
    // the text per channel was most of a 256-vehicle run's recorder start, which the
    // vehicles wait for)
    let mut channel = |w: &mut Mcap, topic: &str, schema_name: &str| -> Result<u16, mcap::McapError> {
        let (sid, text) = match schemas.get(schema_name) {
            Some(known) => known,
            None => {
                let text = schema::json_schema(schema_name)
                    .map(|v| v.to_string())
                    .unwrap_or_default()
                    .into_bytes();
                let id = w.add_schema(schema_name, "jsonschema", &text)?;
                schemas.entry(schema_name.to_string()).or_insert((id, text))
            }
        };
        let id = w.add_channel(*sid, topic, "json", &none)?;
        infos.push(ChannelInfo {
            id,
            topic: topic.to_string(),
            schema_name: schema_name.to_string(),
            schema: text.clone(),
        });
        Ok(id)
    };
    let scene = channel(w, "/scene", "foxglove.SceneUpdate")?;
    let tf = channel(w, "/tf", "foxglove.FrameTransforms")?;
    let log = channel(w, "/log", "foxglove.Log")?;
    let formation = channel(w, "/formation", "swarm.Formation")?;
    let stats = channel(w, "/radio/stats", "swarm.RadioStats")?;
    let (mut sent, mut dropped, mut delivered) = (0, 0, 0);
    if full {
        sent = channel(w, "/radio/sent", "swarm.RadioCopy")?;
        dropped = channel(w, "/radio/dropped", "swarm.RadioCopy")?;
        delivered = channel(w, "/radio/delivered", "swarm.RadioDelivered")?;
    }
    let mut per_vehicle = Vec::new();
    for i in 0..=s.ugvs.len() as u16 {
        let name = VehicleId::from_index(i).name();
        let state = channel(w, &format!("/vehicle/{name}/state"), "swarm.VehicleState")?;
        let (mut input, mut output) = (0, 0);
        if full {
            input = channel(w, &format!("/vehicle/{name}/input"), "swarm.VehicleInput")?;
            output = channel(w, &format!("/vehicle/{name}/output"), "swarm.VehicleOutput")?;
        }
        per_vehicle.push([state, input, output]);
    }
    Ok((
        Channels {
            scene,
            tf,
            log,
            formation,
            stats,
            sent,
            dropped,
            delivered,
            per_vehicle,
        },
        infos,
    ))
}
