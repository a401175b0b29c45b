//! The radio medium: takes what vehicles send, decides per recipient whether and when it
//! arrives, and hands each vehicle its due messages.
//!
//! # What happens to one message
//!
//! A broadcast is posted once ([`Radio::post`]): its content is stored once, in a slot of
//! the medium's message table, and sent to its recipients ([`Radio::send_all`]); every
//! sender → recipient copy ([`Radio::send_copy`]) is only a reference to that slot
//! (message index, arrival time) in the recipient's queue, so the content is never copied
//! per recipient. At a control tick the world takes each recipient's due references
//! ([`Radio::take_due_refs`]) and writes every message due to anyone once into that tick's
//! frame ([`Radio::frame_index`]); a slot is freed when its last reference is taken.
//! [`Radio::send`] / [`Radio::take_due`] are the one-copy forms of the same. A recipient
//! has one queue per link class, each in arrival order; delivery merges them by the same
//! key (tick, arrival time, sequence).
//!
//! A class that only its range can drop (fixed delay; no loss, duplication, per-pair
//! memory, override, partition or recording) takes the *plain* way, with the same
//! counters, sequence numbers and order: a broadcast there is one entry for all its
//! recipients (its key, its message and a bit per recipient that gets a copy), and each
//! recipient keeps a cursor into that log (`shared`), which delivery merges with the
//! queues; at 255 UGVs a tick's broadcasts are about 50 entries instead of 13 000 copies,
//! each a store into a recipient's queue that misses the cache. A recipient that dies is
//! forgotten ([`Radio::forget`]): its copies in flight hold nothing. And the range decides
//! from the squared offset, taking the square root only near a boundary
//! ([`distance_for_range`]).
//!
//! Each copy is decided on its own. The figures are the link
//! class's (`[radio.uav_to_ugv]`, `[radio.ugv_to_ugv]`) with the ordered pair's overrides
//! (`[[radio.pairs]]`) applied. The message then goes through, in this order (the first
//! that drops it is the one counted):
//!
//! 1. **Rate cap** (`rate_msgs_per_s`, `rate_burst_msgs`): a token bucket per link class
//!    and ordered pair, full at the first message, refilled at `rate_msgs_per_s` tokens per
//!    second of send time up to `rate_burst_msgs`; a message finding less than one token is
//!    dropped (`rate_limited`). Since a vehicle broadcasts each message to every recipient
//!    at once, this is a per-sender cap on transmissions, metered per recipient. A message
//!    above the cap consumes no token.
//! 2. **Partition** (`[[radio.partitions]]`): while a window [start_s, end_s) holds (send
//!    time, with 1 ns tolerance at the edges), a message between two vehicles of different
//!    groups is dropped (`dropped_partition`); vehicles of no group are unaffected.
//! 3. **Range** (`range_m`, `range_start_m`): with d the ground distance between sender and
//!    recipient at send time, a message with d > range_m is dropped (`dropped_range`); with
//!    `range_start_m` = d₀ set, one with d₀ < d ≤ range_m = d₁ is dropped with probability
//!    p(d) = 3x² − 2x³, x = ln(d/d₀) / ln(d₁/d₀). x is the share of the link margin used up
//!    under a log-distance path-loss model (PL(d) = PL(d₀) + 10·n·log₁₀(d/d₀) dB, whatever
//!    the exponent n); the smoothstep makes p rise from 0 to 1 with zero slope at both ends.
//! 4. **Random loss** (`loss`): Bernoulli (`dropped_loss`).
//! 5. **Burst loss** (`burst_*`, netem `gemodel p r 1-h 1-k`): a Gilbert–Elliott chain per
//!    link class and ordered pair, starting good; each message is lost with probability
//!    1-h (bad) or 1-k (good) of the current state (`dropped_burst`), then the chain steps
//!    (good → bad with p, bad → good with r). The chain steps once for every message given
//!    to `send` on that pair, whatever the other impairments did, so a mean bad run lasts
//!    1/r messages and the stationary bad share is p/(p+r).
//! 6. **Delay** (`delay_s`, `jitter_s`, `distribution`): `delay_s + jitter_s·X` with X a
//!    standardised uniform on [−1, 1], normal or Pareto (see
//!    [`swarm_scenario::DelayDistribution`]), clipped at 0.
//! 7. **Reorder** (`reorder`, netem `reorder`): with this probability the message skips its
//!    delay: it arrives at its send time, so it is delivered at the next control tick and
//!    overtakes whatever of that pair is still in flight.
//! 8. **Duplication** (`duplicate`): with this probability a second copy is queued too,
//!    with its own delay and reorder draws (`duplicated`).
//!
//! A copy that arrives at `delivered_s` is delivered at the first control tick at or after
//! it, never in the tick it was sent; a recipient gets its messages in arrival order, ties
//! by send sequence. Delay jitter and `reorder` can thus reorder a pair's messages:
//! `reordered` counts the copies delivered before a copy sent earlier on the same ordered
//! pair (whatever the cause).
//!
//! Counters (per link class): `sent` counts calls of `send`; `delivered` counts copies
//! queued for delivery (duplicates included); `dropped` = `dropped_loss` +
//! `dropped_burst` + `dropped_range` + `dropped_partition` + `rate_limited`; so
//! `delivered + dropped = sent + duplicated`.
//!
//! # Determinism
//!
//! Every random decision draws from its own seeded stream per link class and impairment
//! (`radio/<class>/<impairment>`), and every call of `send` draws the same count from each
//! stream whatever the figures and whatever happened to the message (loss 1, burst 2,
//! range 1, duplicate 1, reorder 2, delay 4: two per copy), so changing one figure does not
//! reshuffle the others. The loss stream is the one of earlier versions, so runs without
//! impairments are bit-for-bit those of before. A link class none of whose figures
//! (pair overrides included) is random — no loss, burst, range curve, duplication,
//! reorder or jitter — draws nothing: every outcome there is decided by the figures alone,
//! so skipping its draws changes no result and keeps a clean radio cheap.

mod shared;

use rand::Rng;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use shared::SharedLog;
use std::collections::{BTreeMap, VecDeque};
use swarm_controller::{stream_seed, Message};
use swarm_model::radio::{Delivery, LinkClass, Payload};
use swarm_scenario::{vehicle_index, DelayDistribution, LinkConfig, RadioConfig, PARETO_SHAPE};

/// Message counts of one link class (one count per sender → recipient copy); see the
/// module documentation for what each counts.
/// (Missing counters read as 0, so a metrics.json of before the breakdown still parses.)
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, serde::Deserialize)]
#[serde(default)]
pub struct LinkStats {
    pub sent: u64,
    pub delivered: u64,
    pub dropped: u64,
    pub dropped_loss: u64,
    pub dropped_burst: u64,
    pub dropped_range: u64,
    pub dropped_partition: u64,
    pub rate_limited: u64,
    pub duplicated: u64,
    pub reordered: u64,
    /// Copies of byzantine vehicles' messages, whose content the world rewrote.
    #[serde(skip_serializing_if = "is_zero")]
    pub lies: u64,
}

fn is_zero(n: &u64) -> bool {
    *n == 0
}

/// The random numbers of one message, the same count whatever the figures.
struct Draws {
    loss: f64,
    burst_loss: f64,
    burst_step: f64,
    range: f64,
    duplicate: f64,
    reorder: [f64; 2],
    delay: [[f64; 2]; 2],
}

/// The streams of one link class.
struct Streams {
    loss: ChaCha8Rng,
    burst: ChaCha8Rng,
    range: ChaCha8Rng,
    duplicate: ChaCha8Rng,
    reorder: ChaCha8Rng,
    delay: ChaCha8Rng,
}

impl Streams {
    fn new(seed: u64, class: &str) -> Self {
        let s = |imp: &str| ChaCha8Rng::seed_from_u64(stream_seed(seed, &format!("radio/{class}/{imp}")));
        Self {
            loss: s("loss"),
            burst: s("burst"),
            range: s("range"),
            duplicate: s("duplicate"),
            reorder: s("reorder"),
            delay: s("delay"),
        }
    }

    fn draw(&mut self) -> Draws {
        Draws {
            loss: self.loss.gen(),
            burst_loss: self.burst.gen(),
            burst_step: self.burst.gen(),
            range: self.range.gen(),
            duplicate: self.duplicate.gen(),
            reorder: [self.reorder.gen(), self.reorder.gen()],
            delay: [
                [self.delay.gen(), self.delay.gen()],
                [self.delay.gen(), self.delay.gen()],
            ],
        }
    }
}

/// What the medium remembers of one (link class, ordered pair).
struct PairState {
    /// Gilbert–Elliott state.
    bad: bool,
    /// Token bucket: tokens and the send time they were counted at.
    tokens: f64,
    refilled_s: f64,
    /// The latest (delivery tick, arrival time bits) queued on this pair.
    latest: (u64, u64),
}

impl PairState {
    /// The pair's gates for one message sent at `sent_s`: its token bucket (refilled at
    /// the rate cap, one token a message) and its Gilbert–Elliott chain (a loss drawn in
    /// the state it is in, then a step of the chain). Whether the rate cap stops it and
    /// whether the burst loses it.
    fn gate(&mut self, cfg: &LinkConfig, sent_s: f64, d: &Draws) -> (bool, bool) {
        let mut rate_limited = false;
        if cfg.rate_msgs_per_s.is_finite() {
            self.tokens = (self.tokens + (sent_s - self.refilled_s) * cfg.rate_msgs_per_s).min(cfg.rate_burst_msgs);
            self.refilled_s = sent_s;
            if self.tokens >= 1.0 - 1e-9 {
                self.tokens -= 1.0;
            } else {
                rate_limited = true;
            }
        }
        let p_loss = if self.bad {
            cfg.burst_loss_bad
        } else {
            cfg.burst_loss_good
        };
        let burst_lost = d.burst_loss < p_loss;
        self.bad = if self.bad {
            d.burst_step >= cfg.burst_r
        } else {
            d.burst_step < cfg.burst_p
        };
        (rate_limited, burst_lost)
    }
}

/// The delay of copy `k` of a message: none when it is reordered, else the fixed delay
/// plus the jitter's draw (clipped at 0).
fn copy_delay_s(cfg: &LinkConfig, d: &Draws, k: usize) -> f64 {
    if d.reorder[k] < cfg.reorder {
        0.0
    } else if cfg.jitter_s > 0.0 {
        (cfg.delay_s + cfg.jitter_s * standard(cfg.distribution, d.delay[k])).max(0.0)
    } else {
        cfg.delay_s
    }
}

/// A partition window with each vehicle's group (dense index → group).
struct Window {
    start_s: f64,
    end_s: f64,
    group: Vec<Option<usize>>,
}

impl Window {
    fn separates(&self, t_s: f64, a: u16, b: u16) -> bool {
        if !(t_s >= self.start_s - 1e-9 && t_s < self.end_s - 1e-9) {
            return false;
        }
        let g = |v: u16| self.group.get(v as usize).copied().flatten();
        matches!((g(a), g(b)), (Some(x), Some(y)) if x != y)
    }
}

/// The medium between all vehicles of a run.
pub struct Radio {
    dt_s: f64,
    links: [LinkConfig; 2],
    streams: [Streams; 2],
    /// Whether a class has a random figure anywhere (else its copies draw nothing).
    random: [bool; 2],
    /// Whether a class's every copy takes the plain way ([`Radio::send_plain`]): no random
    /// figure, no loss or duplication, no memory per pair, no override, no partition.
    plain: [bool; 2],
    /// Resolved figures (both classes) of the ordered pairs with overrides.
    overrides: BTreeMap<(u16, u16), [LinkConfig; 2]>,
    /// Only for pairs whose figures need a memory (burst, rate cap, variable delay).
    pairs: BTreeMap<(usize, u16, u16), PairState>,
    windows: Vec<Window>,
    stats: [LinkStats; 2],
    seq: u64,
    /// The message table: each posted message once, with the count of its copies in flight.
    slots: Vec<Slot>,
    free: Vec<u32>,
    /// Per recipient (dense index) and link class: its copies in flight, sorted by
    /// (delivery tick, arrival time bits, sequence). One queue per class, so that with a
    /// fixed delay per class every copy goes last (a UAV beacon's longer delay would
    /// otherwise put every UGV status before the beacons in flight); delivery merges the
    /// two by the same key, which gives the order of one queue.
    queues: Vec<[VecDeque<InFlight>; 2]>,
    /// Per link class: the plain way's broadcasts, each stored once for all its recipients
    /// ([`Radio::send_all`]); delivered in the same merge as the queues.
    shared: [SharedLog; 2],
    /// The fate of every copy sent, when a recording asks for it ([`Radio::set_logging`]).
    log: Option<Vec<CopyRecord>>,
}

/// What became of one copy of a message (a recording's `/radio/sent` and
/// `/radio/dropped`): one record per [`LinkStats::sent`], its counters' reasons spelled
/// as metrics.json's field names.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CopyRecord {
    pub class: LinkClass,
    pub sender: u16,
    pub recipient: u16,
    pub sent_s: f64,
    pub payload: Payload,
    /// None: on its way; else the counter it was dropped under (`dropped_loss`…).
    pub dropped: Option<&'static str>,
    /// When it arrives (the first copy; NaN when dropped).
    pub delivered_s: f64,
    /// Copies on their way (2 when duplicated, 0 when dropped).
    pub copies: u8,
}

/// Index of a message in the medium's table (valid while a copy of it is in flight or
/// between [`Radio::post`] and [`Radio::end_post`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MsgId(u32);

/// One copy that is due: which message, and when it arrived.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Due {
    pub msg: MsgId,
    pub delivered_s: f64,
}

struct Slot {
    msg: Message,
    sent_tick: u64,
    /// Copies in flight, plus one while the message is being posted.
    refs: u32,
    /// The tick (+ 1; 0 = none) of the frame that holds it, and its index there.
    frame_tick: u64,
    frame_index: u32,
}

/// A copy in flight in a recipient's queue: 32 bytes whatever the message.
#[derive(Debug, Clone, Copy)]
struct InFlight {
    /// (delivery tick, arrival time's bits, sequence): the arrival time is
    /// `f64::from_bits(key.1)` (never negative, so its bits sort as it does).
    key: (u64, u64, u64),
    msg: u32,
}

fn class_index(c: LinkClass) -> usize {
    match c {
        LinkClass::UavToUgv => 0,
        LinkClass::UgvToUgv => 1,
    }
}

/// A standardised draw of `dist` (mean 0; half-width 1 for the uniform, standard deviation
/// 1 for the others) from two uniforms in [0, 1).
fn standard(dist: DelayDistribution, u: [f64; 2]) -> f64 {
    match dist {
        DelayDistribution::Uniform => 2.0 * u[0] - 1.0,
        // Box–Muller (the cosine branch); 1 − u is in (0, 1].
        DelayDistribution::Normal => (-2.0 * (1.0 - u[0]).ln()).sqrt() * (std::f64::consts::TAU * u[1]).cos(),
        // Inverse CDF of Pareto(1, α), then standardised.
        DelayDistribution::Pareto => {
            let a = PARETO_SHAPE;
            let y = (1.0 - u[0]).powf(-1.0 / a);
            let mean = a / (a - 1.0);
            let sd = (a / ((a - 1.0) * (a - 1.0) * (a - 2.0))).sqrt();
            (y - mean) / sd
        }
    }
}

/// Loss probability of the range curve at ground distance `d_m` (1 beyond `range_m`).
pub fn range_loss(cfg: &LinkConfig, d_m: f64) -> f64 {
    if d_m > cfg.range_m {
        return 1.0;
    }
    match cfg.range_start_m {
        Some(d0) if d_m > d0 && d0 < cfg.range_m => {
            let x = ((d_m / d0).ln() / (cfg.range_m / d0).ln()).clamp(0.0, 1.0);
            x * x * (3.0 - 2.0 * x)
        }
        _ => 0.0,
    }
}

/// The ground distance of the offset (`dx_m`, `dy_m`) from sender to recipient as the
/// range figures of `cfg` see it: exact (`hypot`) near a boundary of the range and its
/// loss curve; 0 where the squared length is surely below every boundary and infinity
/// where it is surely beyond the range — where `range_loss` and the range test cannot
/// tell them from the exact distance (the margin, 10⁻⁹ of the square, is far above the
/// rounding of three operations). A NaN takes the exact way.
pub fn distance_for_range(cfg: &LinkConfig, dx_m: f64, dy_m: f64) -> f64 {
    let d2 = dx_m * dx_m + dy_m * dy_m;
    let lo = cfg.range_start_m.map_or(cfg.range_m, |d0| d0.min(cfg.range_m));
    if d2 < lo * lo * (1.0 - 1e-9) {
        0.0
    } else if d2 > cfg.range_m * cfg.range_m * (1.0 + 1e-9) {
        f64::INFINITY
    } else {
        dx_m.hypot(dy_m)
    }
}

/// The plain way's counters and its one test for a copy at `d_m`: counts it sent, and
/// dropped by the range (the general way's range test with no draw: 0 < the loss at this
/// distance) or passed.
fn plain_copy_passes(cfg: &LinkConfig, stats: &mut LinkStats, d_m: f64) -> bool {
    stats.sent += 1;
    if 0.0 < range_loss(cfg, d_m) || d_m > cfg.range_m {
        stats.dropped_range += 1;
        stats.dropped += 1;
        return false;
    }
    true
}

/// Whether any outcome of a copy under `c` depends on a random draw.
fn is_random(c: &LinkConfig) -> bool {
    c.loss > 0.0
        || c.burst_p > 0.0
        || c.burst_loss_good > 0.0
        || (c.range_start_m.is_some() && c.range_m.is_finite())
        || c.duplicate > 0.0
        || c.reorder > 0.0
        || c.jitter_s > 0.0
}

impl Draws {
    /// The draws of a class with no random figure: with them every comparison gives the
    /// figures' own answer (a probability of 0 never, of 1 always).
    const NONE: Draws = Draws {
        loss: 0.0,
        burst_loss: 0.0,
        burst_step: 0.0,
        range: 0.0,
        duplicate: 0.0,
        reorder: [0.0; 2],
        delay: [[0.0; 2]; 2],
    };
}

/// The tick a copy sent at `tick` that arrives at `delivered_s` is delivered at: the first
/// control step at or after its arrival, never the step it was sent at.
fn due_tick(delivered_s: f64, dt_s: f64, tick: u64) -> u64 {
    let due = ((delivered_s / dt_s) - 1e-9).ceil().max(0.0) as u64;
    due.max(tick + 1)
}

/// Inserts `copy` into a recipient's queue in key order, searching from the back: with a
/// fixed delay every copy goes last.
fn enqueue(q: &mut VecDeque<InFlight>, copy: InFlight) {
    let mut at = q.len();
    while at > 0 && q[at - 1].key > copy.key {
        at -= 1;
    }
    if at == q.len() {
        q.push_back(copy);
    } else {
        q.insert(at, copy);
    }
}

fn needs_pair_state(c: &LinkConfig) -> bool {
    c.burst_p > 0.0 || c.burst_loss_good > 0.0 || c.rate_msgs_per_s.is_finite() || c.jitter_s > 0.0 || c.reorder > 0.0
}

impl Radio {
    /// The medium of a run with `n_vehicles` vehicles (dense indices; UAV 0), stepped every
    /// `dt_s`. `cfg` is expected to be validated (names that are no vehicle are ignored).
    pub fn new(cfg: &RadioConfig, seed: u64, n_vehicles: usize, dt_s: f64) -> Self {
        let n_ugvs = n_vehicles.saturating_sub(1);
        let mut overrides = BTreeMap::new();
        for p in &cfg.pairs {
            if let (Some(a), Some(b)) = (vehicle_index(&p.from, n_ugvs), vehicle_index(&p.to, n_ugvs)) {
                overrides
                    .entry((a, b))
                    .or_insert([cfg.uav_to_ugv.with(p), cfg.ugv_to_ugv.with(p)]);
            }
        }
        let windows = cfg
            .partitions
            .iter()
            .map(|w| {
                let mut group = vec![None; n_vehicles];
                for (g, names) in w.groups.iter().enumerate() {
                    for name in names {
                        if let Some(slot) = vehicle_index(name, n_ugvs).and_then(|v| group.get_mut(v as usize)) {
                            *slot = Some(g);
                        }
                    }
                }
                Window {
                    start_s: w.start_s,
                    end_s: w.end_s,
                    group,
                }
            })
            .collect();
        let random = [0, 1].map(|ci| {
            let base = [cfg.uav_to_ugv, cfg.ugv_to_ugv][ci];
            is_random(&base) || overrides.values().any(|o: &[LinkConfig; 2]| is_random(&o[ci]))
        });
        let links = [cfg.uav_to_ugv, cfg.ugv_to_ugv];
        let plain = [0, 1].map(|ci| {
            let c = &links[ci];
            !random[ci]
                && overrides.is_empty()
                && cfg.partitions.is_empty()
                && !needs_pair_state(c)
                // (what the general way's `0 < figure` with no draw never drops or doubles)
                && (c.loss <= 0.0 || c.loss.is_nan())
                && (c.duplicate <= 0.0 || c.duplicate.is_nan())
        });
        Self {
            dt_s,
            random,
            plain,
            links,
            streams: [
                Streams::new(seed, LinkClass::UavToUgv.name()),
                Streams::new(seed, LinkClass::UgvToUgv.name()),
            ],
            overrides,
            pairs: BTreeMap::new(),
            windows,
            stats: [LinkStats::default(); 2],
            seq: 0,
            slots: Vec::new(),
            free: Vec::new(),
            queues: (0..n_vehicles).map(|_| [VecDeque::new(), VecDeque::new()]).collect(),
            shared: [SharedLog::new(n_vehicles), SharedLog::new(n_vehicles)],
            log: None,
        }
    }

    /// Keeps a [`CopyRecord`] of every copy sent from now on (off: none is kept).
    pub fn set_logging(&mut self, on: bool) {
        self.log = on.then(Vec::new);
    }

    /// Moves the copies recorded since the last call to `out`.
    pub fn take_log(&mut self, out: &mut Vec<CopyRecord>) {
        if let Some(l) = self.log.as_mut() {
            out.append(l);
        }
    }

    /// Whether a copy's fate over `class` can depend on the distance (a finite range or a
    /// loss curve, for the class or some pair): when not, [`Radio::send_copy`] ignores its
    /// `distance_m`, and a sender need not work it out for each recipient.
    pub fn uses_distance(&self, class: LinkClass) -> bool {
        let c = &self.links[class_index(class)];
        !self.overrides.is_empty() || c.range_m != f64::INFINITY || c.range_start_m.is_some()
    }

    /// The figures that apply to `sender` → `recipient` over `class`.
    pub fn figures(&self, class: LinkClass, sender: u16, recipient: u16) -> LinkConfig {
        let ci = class_index(class);
        self.overrides
            .get(&(sender, recipient))
            .map_or(self.links[ci], |o| o[ci])
    }

    /// Sends `payload` from `sender` at tick `tick` to `recipient` over link class `class`;
    /// `distance_m` is their ground distance at send time (for the range figures). The
    /// one-recipient form of [`Radio::post`] + [`Radio::send_copy`] + [`Radio::end_post`].
    pub fn send(
        &mut self,
        class: LinkClass,
        sender: u16,
        recipient: u16,
        tick: u64,
        payload: Payload,
        distance_m: f64,
    ) {
        let id = self.post(sender, tick, payload);
        self.send_copy(class, id, recipient, distance_m);
        self.end_post(id);
    }

    /// Copies sent so far on class `class` ([`LinkStats::sent`]).
    pub fn sent(&self, class: LinkClass) -> u64 {
        self.stats[class_index(class)].sent
    }

    /// `copies` copies of class `class` carried a lie ([`LinkStats::lies`]).
    pub fn count_lies(&mut self, class: LinkClass, copies: u64) {
        self.stats[class_index(class)].lies += copies;
    }

    /// Stores a message that `sender` broadcasts at tick `tick` once, for
    /// [`Radio::send_copy`] to each recipient; [`Radio::end_post`] when all are done.
    pub fn post(&mut self, sender: u16, tick: u64, payload: Payload) -> MsgId {
        let slot = Slot {
            msg: Message {
                sender,
                sent_s: tick as f64 * self.dt_s,
                payload,
            },
            sent_tick: tick,
            refs: 1,
            frame_tick: 0,
            frame_index: 0,
        };
        match self.free.pop() {
            Some(i) => {
                self.slots[i as usize] = slot;
                MsgId(i)
            }
            None => {
                self.slots.push(slot);
                MsgId(self.slots.len() as u32 - 1)
            }
        }
    }

    /// The posting of `id` is over: its slot is freed once no copy is in flight.
    pub fn end_post(&mut self, id: MsgId) {
        self.release(id);
    }

    fn release(&mut self, id: MsgId) {
        if let Some(s) = self.slots.get_mut(id.0 as usize) {
            s.refs = s.refs.saturating_sub(1);
            if s.refs == 0 {
                self.free.push(id.0);
            }
        }
    }

    /// The content of message `id`.
    pub fn message(&self, id: MsgId) -> Option<&Message> {
        self.slots.get(id.0 as usize).map(|s| &s.msg)
    }

    /// Messages stored now (posted and not yet delivered or dropped everywhere).
    pub fn messages_in_flight(&self) -> usize {
        self.slots.len() - self.free.len()
    }

    /// Sends the copy of posted message `id` to `recipient` over link class `class`;
    /// `distance_m` is their ground distance at send time (for the range figures).
    pub fn send_copy(&mut self, class: LinkClass, id: MsgId, recipient: u16, distance_m: f64) {
        let Some(slot) = self.slots.get(id.0 as usize) else {
            return;
        };
        let (sender, tick, sent_s, payload) = (slot.msg.sender, slot.sent_tick, slot.msg.sent_s, slot.msg.payload);
        let ci = class_index(class);
        if self.plain[ci] && self.log.is_none() {
            self.send_plain(ci, id, tick, sent_s, recipient, distance_m);
            return;
        }
        let cfg = self.figures(class, sender, recipient);
        let d = if self.random[ci] {
            self.streams[ci].draw()
        } else {
            Draws::NONE
        };
        self.stats[ci].sent += 1;
        self.seq += 1;
        let mut state = if needs_pair_state(&cfg) {
            Some(self.pairs.entry((ci, sender, recipient)).or_insert(PairState {
                bad: false,
                tokens: cfg.rate_burst_msgs,
                refilled_s: sent_s,
                latest: (0, 0),
            }))
        } else {
            None
        };
        let (rate_limited, burst_lost) = match state.as_deref_mut() {
            Some(st) => st.gate(&cfg, sent_s, &d),
            None => (false, false),
        };
        let stats = &mut self.stats[ci];
        let partitioned = || self.windows.iter().any(|w| w.separates(sent_s, sender, recipient));
        let counter = if rate_limited {
            Some((&mut stats.rate_limited, "rate_limited"))
        } else if partitioned() {
            Some((&mut stats.dropped_partition, "dropped_partition"))
        } else if d.range < range_loss(&cfg, distance_m) || distance_m > cfg.range_m {
            Some((&mut stats.dropped_range, "dropped_range"))
        } else if d.loss < cfg.loss {
            Some((&mut stats.dropped_loss, "dropped_loss"))
        } else if burst_lost {
            Some((&mut stats.dropped_burst, "dropped_burst"))
        } else {
            None
        };
        let mut record = self.log.is_some().then_some(CopyRecord {
            class,
            sender,
            recipient,
            sent_s,
            payload,
            dropped: None,
            delivered_s: f64::NAN,
            copies: 0,
        });
        if let Some((c, name)) = counter {
            *c += 1;
            stats.dropped += 1;
            if let (Some(l), Some(mut r)) = (self.log.as_mut(), record) {
                r.dropped = Some(name);
                l.push(r);
            }
            return;
        }
        let Some(q) = self.queues.get_mut(recipient as usize).map(|q| &mut q[ci]) else {
            return;
        };
        let copies = if d.duplicate < cfg.duplicate {
            stats.duplicated += 1;
            2
        } else {
            1
        };
        for k in 0..copies {
            if k > 0 {
                self.seq += 1;
            }
            let delivered_s = sent_s + copy_delay_s(&cfg, &d, k);
            if let Some(r) = record.as_mut() {
                if k == 0 {
                    r.delivered_s = delivered_s;
                }
                r.copies += 1;
            }
            let due = due_tick(delivered_s, self.dt_s, tick);
            let key = (due, delivered_s.to_bits());
            if let Some(st) = state.as_deref_mut() {
                if key < st.latest {
                    stats.reordered += 1;
                } else {
                    st.latest = key;
                }
            }
            enqueue(
                q,
                InFlight {
                    key: (key.0, key.1, self.seq),
                    msg: id.0,
                },
            );
            stats.delivered += 1;
            if let Some(s) = self.slots.get_mut(id.0 as usize) {
                s.refs += 1;
            }
        }
        if let (Some(l), Some(r)) = (self.log.as_mut(), record) {
            l.push(r);
        }
    }

    /// [`Radio::send_copy`] for a class whose copies nothing can drop but range, delay by
    /// more than its fixed delay or duplicate (`plain`), and with no recording: the same
    /// counters, sequence numbers and queue order as the general way, without its figures
    /// per pair, draws and records (at 255 UGVs a tick sends about 13 000 copies).
    fn send_plain(&mut self, ci: usize, id: MsgId, tick: u64, sent_s: f64, recipient: u16, distance_m: f64) {
        let cfg = &self.links[ci];
        let stats = &mut self.stats[ci];
        self.seq += 1;
        if !plain_copy_passes(cfg, stats, distance_m) {
            return;
        }
        let Some(q) = self.queues.get_mut(recipient as usize).map(|q| &mut q[ci]) else {
            return;
        };
        let delivered_s = sent_s + cfg.delay_s;
        let due = due_tick(delivered_s, self.dt_s, tick);
        enqueue(
            q,
            InFlight {
                key: (due, delivered_s.to_bits(), self.seq),
                msg: id.0,
            },
        );
        stats.delivered += 1;
        if let Some(s) = self.slots.get_mut(id.0 as usize) {
            s.refs += 1;
        }
    }

    /// Sends posted message `id` to each of `recipients` (recipient, and its ground offset
    /// from the sender at send time, x and y in m) over link class `class`:
    /// [`Radio::send_copy`] to each in turn with the distance of [`distance_for_range`] —
    /// the same counters, sequence numbers and deliveries as with the exact distance. On
    /// the plain way the broadcast is stored once for all its recipients (a bit each)
    /// instead of a copy in each queue.
    pub fn send_all(&mut self, class: LinkClass, id: MsgId, recipients: impl IntoIterator<Item = (u16, [f64; 2])>) {
        let ci = class_index(class);
        let Some(slot) = self.slots.get(id.0 as usize) else {
            return;
        };
        let (sender, tick, sent_s) = (slot.msg.sender, slot.sent_tick, slot.msg.sent_s);
        let cfg = self.links[ci];
        let delivered_s = sent_s + cfg.delay_s;
        let due = due_tick(delivered_s, self.dt_s, tick);
        // (the key of every copy but its sequence number, which only orders copies of
        // different broadcasts: the broadcast's first stands for all of them)
        let first = self.seq + 1;
        let key = (due, delivered_s.to_bits(), first);
        if !(self.plain[ci] && self.log.is_none() && self.shared[ci].accepts(key)) {
            for (to, [dx, dy]) in recipients {
                let d = distance_for_range(&self.figures(class, sender, to), dx, dy);
                self.send_copy(class, id, to, d);
            }
            return;
        }
        let log = &mut self.shared[ci];
        let stats = &mut self.stats[ci];
        log.open();
        for (to, [dx, dy]) in recipients {
            // (send_plain's counters and test, copy by copy)
            self.seq += 1;
            if plain_copy_passes(&cfg, stats, distance_for_range(&cfg, dx, dy)) && log.add(to) {
                stats.delivered += 1;
            }
        }
        // (a recipient named twice holds one copy: the log counts each once)
        let held = log.close(key, id.0);
        if let Some(s) = self.slots.get_mut(id.0 as usize) {
            s.refs += held;
        }
    }

    /// Recipient `recipient` will never take a copy again (it is dead): its copies in
    /// flight are dropped, so that they hold no message and no broadcast stored once.
    pub fn forget(&mut self, recipient: u16) {
        let mut gone = Vec::new();
        if let Some(qs) = self.queues.get_mut(recipient as usize) {
            for q in qs.iter_mut() {
                gone.extend(q.drain(..).map(|c| c.msg));
            }
        }
        for log in self.shared.iter_mut() {
            log.forget(recipient, |m| gone.push(m));
        }
        for m in gone {
            self.release(MsgId(m));
        }
    }

    /// Removes the copies due for `recipient` at `tick` and appends them to `out`, in
    /// arrival order. Each taken copy must be given back with [`Radio::release_due`].
    pub fn take_due_refs(&mut self, recipient: u16, tick: u64, out: &mut Vec<Due>) {
        let Some(queues) = self.queues.get_mut(recipient as usize) else {
            return;
        };
        let shared = &mut self.shared;
        // Four sources in key order each: the two classes' queues and stored broadcasts.
        let mut heads: [Option<(shared::Key, u32)>; 4] = [None; 4];
        let front = |q: &VecDeque<InFlight>| q.front().filter(|c| c.key.0 <= tick).map(|c| (c.key, c.msg));
        for ci in 0..2 {
            heads[ci] = front(&queues[ci]);
            heads[2 + ci] = shared[ci].peek(recipient, tick);
        }
        loop {
            // the earliest key of the sources' first due copies (keys are unique)
            let (mut best, mut n) = (None, 0);
            for (k, h) in heads.iter().enumerate() {
                if let Some((key, _)) = *h {
                    n += 1;
                    if best.is_none_or(|(b, _)| key < b) {
                        best = Some((key, k));
                    }
                }
            }
            let others = n > 1;
            let Some((_, k)) = best else { break };
            // (one source with due copies, the common case: all of it in a row)
            let next = |k: usize, queues: &mut [VecDeque<InFlight>; 2], shared: &mut [SharedLog; 2]| {
                if k < 2 {
                    queues[k].pop_front();
                    front(&queues[k])
                } else {
                    shared[k - 2].pop(recipient);
                    shared[k - 2].peek(recipient, tick)
                }
            };
            if others {
                if let Some((key, msg)) = heads[k] {
                    out.push(Due {
                        msg: MsgId(msg),
                        delivered_s: f64::from_bits(key.1),
                    });
                }
                heads[k] = next(k, queues, shared);
            } else if k >= 2 {
                shared[k - 2].take_all(recipient, tick, |key, msg| {
                    out.push(Due {
                        msg: MsgId(msg),
                        delivered_s: f64::from_bits(key.1),
                    })
                });
                break;
            } else {
                while let Some((key, msg)) = heads[k] {
                    out.push(Due {
                        msg: MsgId(msg),
                        delivered_s: f64::from_bits(key.1),
                    });
                    heads[k] = next(k, queues, shared);
                }
                break;
            }
        }
        for log in shared.iter_mut() {
            log.trim();
        }
    }

    /// A copy taken by [`Radio::take_due_refs`] is done with (delivered or lost).
    pub fn release_due(&mut self, d: Due) {
        self.release(d.msg);
    }

    /// The index of message `id` in the frame of tick `tick`: appended to `frame` the
    /// first time it is asked for at that tick, the same index for every later recipient.
    /// `frame` must be emptied at the start of each tick and hold only this tick's frame.
    pub fn frame_index(&mut self, id: MsgId, tick: u64, frame: &mut Vec<Message>) -> u32 {
        let Some(s) = self.slots.get_mut(id.0 as usize) else {
            return u32::MAX;
        };
        if s.frame_tick != tick + 1 {
            s.frame_tick = tick + 1;
            s.frame_index = frame.len() as u32;
            frame.push(s.msg);
        }
        s.frame_index
    }

    /// Removes and returns the messages due for `recipient` at `tick`, in arrival order
    /// (each its own copy; the world hands them out through a shared frame instead).
    pub fn take_due(&mut self, recipient: u16, tick: u64, out: &mut Vec<Delivery>) {
        let mut due = Vec::new();
        self.take_due_refs(recipient, tick, &mut due);
        for d in due {
            if let Some(m) = self.message(d.msg) {
                out.push(Delivery {
                    sender: m.sender,
                    sent_s: m.sent_s,
                    delivered_s: d.delivered_s,
                    payload: m.payload,
                });
            }
            self.release_due(d);
        }
    }

    pub fn stats(&self) -> BTreeMap<String, LinkStats> {
        LinkClass::ALL
            .iter()
            .map(|c| (c.name().to_string(), self.stats[class_index(*c)]))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use swarm_model::Vector2;

    fn beacon() -> Payload {
        Payload::UavBeacon {
            vl: Vector2::zeros(),
            on_target: false,
        }
    }

    /// The plain way (fixed delays, range only, no recording: each broadcast stored once
    /// for all its recipients) is a shortcut of the general way, which a recording forces
    /// (a copy per recipient): the same deliveries in the same order, the same counters and
    /// the same messages stored, on a mix of both classes with different delays (a UAV
    /// beacon's copies in flight behind every UGV status), senders and recipients at
    /// random, some beyond range, one recipient frozen for a while and one dying with
    /// copies in flight. Each take is in key order: by arrival time, then by the order of
    /// sending, across the two classes.
    #[test]
    fn plain_copies_are_the_general_way_bit_for_bit_and_merge_in_arrival_order() {
        use rand::{Rng, SeedableRng};
        let cfg = RadioConfig {
            uav_to_ugv: LinkConfig {
                delay_s: 0.5,
                range_m: 30.0,
                ..LinkConfig::default()
            },
            ugv_to_ugv: LinkConfig {
                delay_s: 0.07,
                range_m: 12.0,
                ..LinkConfig::default()
            },
            ..RadioConfig::default()
        };
        let n = 9u16;
        let mut plain = Radio::new(&cfg, 3, n as usize, 0.02);
        let mut general = Radio::new(&cfg, 3, n as usize, 0.02);
        general.set_logging(true);
        assert_eq!(plain.plain, [true, true], "these figures take the plain way");
        assert!(plain.uses_distance(LinkClass::UgvToUgv) && plain.uses_distance(LinkClass::UavToUgv));
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let (mut delivered, mut records) = (0usize, Vec::new());
        let mut dead = u16::MAX;
        for tick in 0..400u64 {
            for _ in 0..rng.gen_range(0..4) {
                let sender = rng.gen_range(0..n);
                let class = if sender == 0 {
                    LinkClass::UavToUgv
                } else {
                    LinkClass::UgvToUgv
                };
                let payload = Payload::UgvStatus {
                    pos: Vector2::new(rng.gen_range(-9.0..9.0), tick as f64),
                    vel: Vector2::zeros(),
                    phase: swarm_model::radio::Phase::Approach,
                };
                let ids = [plain.post(sender, tick, payload), general.post(sender, tick, payload)];
                let to: Vec<(u16, [f64; 2])> = (1..n)
                    .filter(|&k| k != sender && k != dead)
                    .map(|k| {
                        let a: f64 = rng.gen_range(0.0..std::f64::consts::TAU);
                        // some exactly at a range (12 m, 30 m) give or take an ulp or two
                        let d = match rng.gen_range(0..4) {
                            0 => 12.0 * (1.0 + rng.gen_range(-3..=3) as f64 * f64::EPSILON),
                            1 => 30.0 * (1.0 + rng.gen_range(-3..=3) as f64 * f64::EPSILON),
                            _ => rng.gen_range(0.0..16.0),
                        };
                        (k, [d * a.cos(), d * a.sin()])
                    })
                    .collect();
                // the plain way stores each broadcast once and skips most square roots;
                // the general way copies, with the exact distance
                plain.send_all(class, ids[0], to.iter().copied());
                for &(to, [dx, dy]) in &to {
                    general.send_copy(class, ids[1], to, dx.hypot(dy));
                }
                plain.end_post(ids[0]);
                general.end_post(ids[1]);
            }
            if tick == 250 {
                // a recipient dies with copies in flight: it takes nothing more
                dead = 3;
                plain.forget(dead);
                general.forget(dead);
            }
            for to in 1..n {
                // recipient 5 is frozen for a while: its copies wait for it
                if to == dead || (to == 5 && (100..160).contains(&tick)) {
                    continue;
                }
                let (mut a, mut b) = (Vec::new(), Vec::new());
                plain.take_due(to, tick, &mut a);
                general.take_due(to, tick, &mut b);
                assert_eq!(a, b, "tick {tick}, recipient {to}");
                if to == 5 && tick == 160 {
                    assert!(a.len() > 20, "the frozen recipient's copies waited: {}", a.len());
                }
                // arrival order: delivery time, then the sending order (the tick here)
                assert!(
                    a.windows(2)
                        .all(|w| (w[0].delivered_s, w[0].sent_s) <= (w[1].delivered_s, w[1].sent_s)),
                    "{a:?}"
                );
                delivered += a.len();
            }
            assert_eq!(plain.messages_in_flight(), general.messages_in_flight());
            general.take_log(&mut records);
        }
        // everything sent more than the longest delay ago is taken: nothing stays stored
        // (the dead recipient's copies in flight were dropped, not kept)
        assert!(plain.messages_in_flight() < 40, "{}", plain.messages_in_flight());
        assert!(plain.shared.iter().all(|l| l.len() < 40));
        assert_eq!(plain.stats(), general.stats());
        let st = plain.stats();
        let ugv = st["ugv_to_ugv"];
        assert!(ugv.dropped_range > 100 && ugv.delivered > 1000, "{ugv:?}");
        assert!(st["uav_to_ugv"].delivered > 100, "{st:?}");
        assert!(delivered > 2000);
        // the general way did record every copy; the plain one records none
        assert_eq!(records.len() as u64, st.values().map(|s| s.sent).sum::<u64>());
        let mut none = Vec::new();
        plain.take_log(&mut none);
        assert!(none.is_empty());
        // with no finite range anywhere the distance is not needed
        let free = Radio::new(&RadioConfig::default(), 3, n as usize, 0.02);
        assert!(!free.uses_distance(LinkClass::UgvToUgv));
    }

    /// The distance `send_all` works with decides the range and its loss curve as the
    /// exact one does, at random offsets from a centimetre to kilometres and within a few
    /// ulps of each boundary.
    #[test]
    fn the_distance_for_the_range_decides_as_the_exact_distance() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let mut near = 0;
        for _ in 0..200_000 {
            let range_m = 10f64.powf(rng.gen_range(-2.0..4.0));
            let cfg = LinkConfig {
                range_m,
                range_start_m: rng.gen_bool(0.5).then(|| range_m * rng.gen_range(0.1..1.2)),
                ..LinkConfig::default()
            };
            let edge = [Some(range_m), cfg.range_start_m][rng.gen_range(0..2)].unwrap_or(range_m);
            let d = if rng.gen_bool(0.5) {
                near += 1;
                edge * (1.0 + rng.gen_range(-4..=4) as f64 * f64::EPSILON)
            } else {
                edge * rng.gen_range(0.0..3.0)
            };
            let a: f64 = rng.gen_range(0.0..std::f64::consts::TAU);
            let (dx, dy) = (d * a.cos(), d * a.sin());
            let (exact, quick) = (dx.hypot(dy), distance_for_range(&cfg, dx, dy));
            assert_eq!(
                (range_loss(&cfg, quick).to_bits(), quick > cfg.range_m),
                (range_loss(&cfg, exact).to_bits(), exact > cfg.range_m),
                "{cfg:?} at ({dx}, {dy}): {quick} for {exact}"
            );
        }
        assert!(near > 90_000);
        let free = LinkConfig::default();
        assert_eq!(distance_for_range(&free, 3.0, 4.0), 0.0, "no range: no square root");
        assert!(distance_for_range(&free, f64::NAN, 0.0).is_nan());
    }

    #[test]
    fn fixed_delay_is_honoured_to_the_tick() {
        let cfg = RadioConfig {
            uav_to_ugv: LinkConfig {
                delay_s: 0.5,
                ..LinkConfig::default()
            },
            ugv_to_ugv: LinkConfig {
                delay_s: 0.1,
                ..LinkConfig::default()
            },
            ..RadioConfig::default()
        };
        let mut r = Radio::new(&cfg, 1, 3, 0.02);
        r.send(LinkClass::UavToUgv, 0, 1, 10, beacon(), 0.0);
        let mut out = Vec::new();
        r.take_due(1, 34, &mut out);
        assert!(out.is_empty());
        r.take_due(1, 35, &mut out);
        assert_eq!(out.len(), 1);
        assert!((out[0].sent_s - 0.2).abs() < 1e-12 && (out[0].delivered_s - 0.7).abs() < 1e-12);
    }

    #[test]
    fn bernoulli_loss_rate_and_same_seed_same_drops() {
        let cfg = RadioConfig {
            uav_to_ugv: LinkConfig {
                delay_s: 0.0,
                loss: 0.3,
                ..LinkConfig::default()
            },
            ..RadioConfig::default()
        };
        let n = 20_000u64;
        let run = |seed| {
            let mut r = Radio::new(&cfg, seed, 2, 0.02);
            let mut got = Vec::new();
            for k in 0..n {
                r.send(LinkClass::UavToUgv, 0, 1, k, beacon(), 0.0);
            }
            r.take_due(1, u64::MAX, &mut got);
            (
                r.stats()["uav_to_ugv"],
                got.iter().map(|d| d.sent_s.to_bits()).collect::<Vec<_>>(),
            )
        };
        let (s, a) = run(5);
        // 4.5 sigma of a binomial(n, 0.3)
        let sigma = (n as f64 * 0.3 * 0.7).sqrt();
        assert!(((s.dropped as f64) - 0.3 * n as f64).abs() < 4.5 * sigma, "{s:?}");
        assert_eq!(s.sent, n);
        assert_eq!(s.delivered + s.dropped, n);
        assert_eq!(run(5).1, a, "same seed, same drops");
        assert_ne!(run(6).1, a, "another seed, other drops");
    }
}
