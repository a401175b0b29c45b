//! The lockstep wake-up barrier: a few futex words in a small shared-memory file of the
//! run (`/dev/shm/swarm-<uid>/<prefix>swarm.barrier`: in the user's own 0700 root, so
//! that no other user can make it first), so that a lockstep tick costs the world O(1)
//! system calls whatever the number of vehicles — one broadcast `FUTEX_WAKE` starts a tick,
//! one wake-up comes back when the last reply is in — instead of one event datagram per
//! vehicle each way.
//!
//! The words are only a hint of *when* to look: every sample still travels over the run's
//! iceoryx2 services, and the world decides from those samples which replies of this tick
//! arrived (waiting again, up to its deadline, when some are missing). Everything read
//! from the words is untrusted (any process of the user can map the file and write them):
//! a scribbled word can cause a spurious wake-up or a late one (every wait has a timeout
//! bounded by the caller's deadline), never a hang or a different result.
//!
//! The vehicles come in a few release groups ([`groups_for`]: one below 128 vehicles, up
//! to [`MAX_GROUPS`]; vehicle `i` is in group `i mod groups`), each with a `gen` word of
//! its own, so that the vehicles released first run on the other cores while the world
//! publishes the inputs of the next group: a tick still costs the world O(1) calls, one
//! broadcast per group.
//!
//! Protocol (one tick):
//! 1. world: [`Barrier::begin`] (`done` = 0, `target` = the vehicles it waits for through
//!    the barrier), then publishes the frame; then, group after group, the group's inputs
//!    on iceoryx2 and [`Barrier::release_group`] (its `gen` += 1, `FUTEX_WAKE` every waiter
//!    on it);
//! 2. vehicle: waits on its group's `gen` ([`Barrier::wait_generation`], having read it
//!    before looking at its subscriber, so no release is lost), takes its input, sends its
//!    reply on iceoryx2, then [`Barrier::arrive`] (`done` += 1; the arrival that reaches
//!    `target`, and every one after it, wakes the waiter on `done`; with several groups
//!    so does the one that reaches `early`, [`early_for`]: all groups but one, on average);
//! 3. world: reads `done` before it drains the replies; while some are missing it waits on
//!    `done` with that value ([`Barrier::wait_done`]), which returns at once if an arrival
//!    came meanwhile (woken early, it drains what is in while the last group runs).
//!
//! A reply that comes late (a vehicle that missed its deadline answering the previous
//! tick) only counts `done` up early: the world drains, finds a reply missing and waits
//! again, and every arrival past `target` wakes it. [`Barrier::stop`] sets the `stop` word
//! and releases every group: a vehicle that sees it looks at its stop event (the word
//! itself is a hint: only the event stops it).
//!
//! The file is created exclusively (`O_EXCL`, `O_NOFOLLOW`) with mode 0600 by the world;
//! a vehicle maps it only when it is a regular file of this user that nobody else may
//! open, of the right size and magic. The world removes it when its [`Barrier`] drops;
//! after a crash its name starts with the run's prefix, so the run clean-up
//! (`cleanup::remove_prefix`) removes it with iceoryx2's files.

use std::fs::File;
use std::os::unix::fs::{MetadataExt, OpenOptionsExt};
use std::os::unix::io::AsRawFd;
use std::path::PathBuf;
use std::ptr::NonNull;
use std::sync::atomic::{AtomicU32, AtomicU64, Ordering};
use std::time::Duration;

/// What the file's first word must hold ("SWBR", protocol 2: release groups).
pub const MAGIC: u32 = 0x5357_4202;
/// The name of the file after the run's prefix.
pub const SUFFIX: &str = "swarm.barrier";

/// The shared words, each group on a cache line of its own (the vehicles read `gen` and
/// write `done`; the world writes `gen` and reads `done`).
#[repr(C, align(64))]
struct Line<T>(T);

#[repr(C)]
struct Words {
    /// The magic, then the number of release groups (written once, by the world).
    head: Line<[AtomicU32; 2]>,
    /// Each release group's generation (vehicle `i` is in group `i mod groups`).
    gen: [Line<AtomicU32>; MAX_GROUPS],
    /// `done`, `target` and `early` together: an arrival reads all three.
    count: Line<[AtomicU32; 3]>,
    stop: Line<AtomicU32>,
    /// One bit per vehicle that arrived this tick (cleared by `begin`): the world tells
    /// by it which vehicle answered without arriving.
    arrived: Line<[AtomicU64; ARRIVED_WORDS]>,
}

/// Words of the arrival bits: one bit for each of up to 1088 vehicles (a scenario has
/// at most 1025).
const ARRIVED_WORDS: usize = 17;

/// The most release groups a barrier has (see [`groups_for`]).
pub const MAX_GROUPS: usize = 4;

/// How many groups the world releases a tick's vehicles in, one after the other: at
/// most [`MAX_GROUPS`], one for every 64 vehicles (one below 128). While it publishes
/// the inputs of a group and the next, the vehicles of the groups released already run
/// on the other cores, instead of every core but the world's waiting for the last input.
pub fn groups_for(n_vehicles: usize) -> usize {
    (n_vehicles / 64).clamp(1, MAX_GROUPS)
}

/// The arrival of a tick of `target` that wakes the world early, with `groups` release
/// groups: once all groups but one have arrived, on average (`target − target / groups`),
/// so that the world drains their replies while the last group's vehicles still run,
/// instead of draining every reply after the last arrival with the other cores idle.
/// None (0, which no arrival reaches) with one group. The word is a hint like the others:
/// a vehicle that does not wake early (a Python vehicle) only leaves the draining late.
pub fn early_for(target: u32, groups: usize) -> u32 {
    match groups {
        0 | 1 => 0,
        g => target - target / g as u32,
    }
}

/// Puts this process under `SCHED_BATCH` (no privilege needed), as a process waiting on
/// the barrier in lockstep should be: the world wakes every vehicle of a release group
/// with one broadcast, and a vehicle woken so should queue behind the one running, not
/// preempt it. Under `SCHED_OTHER` each wake-up could preempt the vehicle running on the
/// other core (an interrupt between the cores for each, and a switch); under
/// `SCHED_BATCH` the wake-ups only queue, each vehicle runs its step to its wait. The
/// world stays `SCHED_OTHER` (it is on every tick's critical path), and so does a
/// realtime vehicle (its timer must preempt).
pub fn batch_scheduling() -> std::io::Result<()> {
    let p = libc::sched_param { sched_priority: 0 };
    // SAFETY: sched_setscheduler on this process (pid 0) only reads the sched_param we own.
    if unsafe { libc::sched_setscheduler(0, libc::SCHED_BATCH, &p) } != 0 {
        return Err(std::io::Error::last_os_error());
    }
    Ok(())
}

/// The environment variable that sets the number of release groups (tests, benchmarks).
pub const GROUPS_ENV: &str = "SWARM_BARRIER_GROUPS";

/// The release groups of a run of `n_vehicles`: [`GROUPS_ENV`] when set (1 to
/// [`MAX_GROUPS`]; anything else is refused, naming the variable), else [`groups_for`].
pub fn groups_for_run(n_vehicles: usize) -> Result<usize, String> {
    match std::env::var(GROUPS_ENV) {
        Err(_) => Ok(groups_for(n_vehicles)),
        Ok(v) => match v.trim().parse::<usize>() {
            Ok(g) if (1..=MAX_GROUPS).contains(&g) => Ok(g),
            _ => Err(format!(
                "environment variable {GROUPS_ENV} = `{v}`: expected the number of release groups, 1 to {MAX_GROUPS}"
            )),
        },
    }
}

/// The size of the file (one page).
pub const SIZE: usize = 4096;
const _: () = assert!(std::mem::size_of::<Words>() <= SIZE);

#[derive(Debug, thiserror::Error)]
pub enum BarrierError {
    #[error("the barrier {}: {source}", .path.display())]
    Io { path: PathBuf, source: std::io::Error },
    #[error("the barrier {} is not the run's: {why}", .path.display())]
    Foreign { path: PathBuf, why: String },
}

impl BarrierError {
    /// The file does not exist (a world without a barrier: use the events).
    pub fn is_not_found(&self) -> bool {
        matches!(self, BarrierError::Io { source, .. } if source.kind() == std::io::ErrorKind::NotFound)
    }
}

/// How a wait on a word ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Wake {
    /// Woken (or the word no longer held the value seen: something changed meanwhile).
    Woken,
    /// The timeout passed.
    TimedOut,
    /// A signal interrupted the wait.
    Interrupted,
}

/// One mapping of a run's barrier file.
#[derive(Debug)]
pub struct Barrier {
    words: NonNull<Words>,
    /// The owner (the world) removes the file when it drops.
    owned: Option<PathBuf>,
}

// SAFETY: the mapping is only ever accessed through atomics, and it lives (is unmapped)
// exactly as long as the Barrier; any thread may use or drop it.
unsafe impl Send for Barrier {}
// SAFETY: as above: every access is an atomic operation on shared memory.
unsafe impl Sync for Barrier {}

/// Where the barrier file of the run of `prefix` is.
pub fn path(prefix: &str) -> PathBuf {
    crate::cleanup::root_path().join(format!("{prefix}{SUFFIX}"))
}

fn io(path: &std::path::Path) -> impl FnOnce(std::io::Error) -> BarrierError + '_ {
    move |source| BarrierError::Io {
        path: path.to_path_buf(),
        source,
    }
}

impl Barrier {
    /// Creates the barrier of the run of `prefix` (the world; exclusive, mode 0600),
    /// whose vehicles are released in `groups` groups (clamped to 1..=[`MAX_GROUPS`]).
    pub fn create(prefix: &str, groups: usize) -> Result<Self, BarrierError> {
        let path = path(prefix);
        // (the root, made and held as for any process of a run)
        crate::cleanup::hold_root().map_err(|e| BarrierError::Io {
            path: path.clone(),
            source: std::io::Error::other(e.to_string()),
        })?;
        let file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create_new(true)
            .mode(0o600)
            .custom_flags(libc::O_NOFOLLOW | libc::O_CLOEXEC)
            .open(&path)
            .map_err(io(&path))?;
        let b = file
            .set_len(SIZE as u64)
            .map_err(io(&path))
            .and_then(|()| Self::map(&file, &path));
        match b {
            Ok(mut b) => {
                b.w().head.0[1].store(groups.clamp(1, MAX_GROUPS) as u32, Ordering::Relaxed);
                b.w().head.0[0].store(MAGIC, Ordering::Release);
                b.owned = Some(path);
                Ok(b)
            }
            Err(e) => {
                let _ = std::fs::remove_file(&path);
                Err(e)
            }
        }
    }

    /// Opens the barrier of the run of `prefix` (a vehicle): only a regular file of this
    /// user, mode 0600 or stricter, of the barrier's size and magic.
    pub fn open(prefix: &str) -> Result<Self, BarrierError> {
        let path = path(prefix);
        let file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .custom_flags(libc::O_NOFOLLOW | libc::O_CLOEXEC | libc::O_NONBLOCK)
            .open(&path)
            .map_err(io(&path))?;
        let m = file.metadata().map_err(io(&path))?;
        let foreign = |why: String| BarrierError::Foreign {
            path: path.clone(),
            why,
        };
        // SAFETY: getuid has no preconditions and cannot fail.
        let me = unsafe { libc::getuid() };
        if !m.file_type().is_file() {
            return Err(foreign("not a regular file".into()));
        }
        if m.uid() != me {
            return Err(foreign(format!("it belongs to uid {}, not {me}", m.uid())));
        }
        if m.mode() & 0o077 != 0 {
            return Err(foreign(format!("mode {:o}: others may open it", m.mode() & 0o777)));
        }
        if m.len() != SIZE as u64 {
            return Err(foreign(format!("{} bytes, not {SIZE}", m.len())));
        }
        let b = Self::map(&file, &path)?;
        let magic = b.w().head.0[0].load(Ordering::Acquire);
        if magic != MAGIC {
            return Err(foreign(format!("magic {magic:#x}, not {MAGIC:#x}")));
        }
        Ok(b)
    }

    fn map(file: &File, path: &std::path::Path) -> Result<Self, BarrierError> {
        // SAFETY: a fresh shared mapping of SIZE bytes of a file we hold open (its size is
        // SIZE, checked or set by the caller); the kernel picks the address. The mapping
        // outlives the descriptor, which may close after this call.
        let p = unsafe {
            libc::mmap(
                std::ptr::null_mut(),
                SIZE,
                libc::PROT_READ | libc::PROT_WRITE,
                libc::MAP_SHARED,
                file.as_raw_fd(),
                0,
            )
        };
        if p == libc::MAP_FAILED {
            return Err(io(path)(std::io::Error::last_os_error()));
        }
        let words = NonNull::new(p.cast::<Words>()).ok_or_else(|| BarrierError::Foreign {
            path: path.to_path_buf(),
            why: "mapped at address 0".into(),
        })?;
        Ok(Self { words, owned: None })
    }

    fn w(&self) -> &Words {
        // SAFETY: `words` points to a live mapping of SIZE ≥ size_of::<Words>() bytes,
        // page-aligned (so aligned for Words), for as long as `self`; Words holds only
        // atomics, for which any bit pattern is valid and shared mutation is sound.
        unsafe { self.words.as_ref() }
    }

    fn done_word(&self) -> &AtomicU32 {
        &self.w().count.0[0]
    }

    fn target_word(&self) -> &AtomicU32 {
        &self.w().count.0[1]
    }

    fn early_word(&self) -> &AtomicU32 {
        &self.w().count.0[2]
    }

    /// World: a tick begins; `target` vehicles are expected to arrive. Call before
    /// publishing the tick's inputs.
    pub fn begin(&self, target: u32) {
        for w in &self.w().arrived.0 {
            w.store(0, Ordering::Relaxed);
        }
        self.target_word().store(target, Ordering::Relaxed);
        self.early_word()
            .store(early_for(target, self.groups()), Ordering::Relaxed);
        self.done_word().store(0, Ordering::Release);
    }

    /// The number of release groups the file says (clamped to 1..=[`MAX_GROUPS`]: the
    /// word is untrusted, a wrong one only wakes a vehicle late, at its wait's timeout).
    pub fn groups(&self) -> usize {
        (self.w().head.0[1].load(Ordering::Relaxed) as usize).clamp(1, MAX_GROUPS)
    }

    /// The release group of vehicle `index` ([`Barrier::groups`] of them).
    pub fn group_of(&self, index: u16) -> usize {
        usize::from(index) % self.groups()
    }

    fn gen_word(&self, group: usize) -> &AtomicU32 {
        &self.w().gen[group % MAX_GROUPS].0
    }

    /// World: the inputs of release group `group` are published (and the frame): wake
    /// every vehicle of the group waiting on the barrier.
    pub fn release_group(&self, group: usize) {
        let w = self.gen_word(group);
        w.fetch_add(1, Ordering::AcqRel);
        futex_wake(w, i32::MAX);
    }

    /// World: wake every vehicle waiting on the barrier, whatever its group.
    pub fn release(&self) {
        for g in 0..MAX_GROUPS {
            self.release_group(g);
        }
    }

    /// World: how many arrivals the word counts now (read before draining the replies,
    /// handed to [`Barrier::wait_done`]).
    pub fn done(&self) -> u32 {
        self.done_word().load(Ordering::Acquire)
    }

    /// World: waits at most `timeout` until `done` no longer holds `seen` and an arrival
    /// woke it (at once when it changed already).
    pub fn wait_done(&self, seen: u32, timeout: Duration) -> Wake {
        futex_wait(self.done_word(), seen, timeout)
    }

    /// World: the run is over; wake every vehicle so that it looks at its stop event.
    pub fn stop(&self) {
        self.w().stop.0.store(1, Ordering::Release);
        self.release();
    }

    /// Vehicle: the current generation of its release group (read before looking for
    /// an input).
    pub fn generation(&self, group: usize) -> u32 {
        self.gen_word(group).load(Ordering::Acquire)
    }

    /// Vehicle: waits at most `timeout` for a release of its group after generation
    /// `seen` (at once when there was one already).
    pub fn wait_generation(&self, group: usize, seen: u32, timeout: Duration) -> Wake {
        futex_wait(self.gen_word(group), seen, timeout)
    }

    /// World: whether vehicle `index` arrived since the tick began (a hint like every
    /// word: a process of the user may write it).
    pub fn arrived(&self, index: u16) -> bool {
        let (k, bit) = (usize::from(index) / 64, u32::from(index) % 64);
        self.w()
            .arrived
            .0
            .get(k)
            .is_some_and(|w| w.load(Ordering::Acquire) & (1 << bit) != 0)
    }

    /// Vehicle `index`: its reply is sent; it marks its arrival, and the last expected
    /// arrival (and any after it) wakes the world, and so does the early one
    /// ([`early_for`]). Returns whether it woke.
    pub fn arrive(&self, index: u16) -> bool {
        let (k, bit) = (usize::from(index) / 64, u32::from(index) % 64);
        if let Some(w) = self.w().arrived.0.get(k) {
            w.fetch_or(1 << bit, Ordering::Release);
        }
        let now = self.done_word().fetch_add(1, Ordering::AcqRel).wrapping_add(1);
        let target = self.target_word().load(Ordering::Acquire);
        let early = self.early_word().load(Ordering::Acquire);
        let wake = now >= target || (early != 0 && now == early);
        if wake {
            // every waiter: a process of the user waiting on the word too cannot take the
            // world's wake-up
            futex_wake(self.done_word(), i32::MAX);
        }
        wake
    }

    /// Vehicle: the stop word is set (a hint: the stop event decides).
    pub fn stopping(&self) -> bool {
        self.w().stop.0.load(Ordering::Acquire) != 0
    }
}

impl Drop for Barrier {
    fn drop(&mut self) {
        // SAFETY: unmaps exactly the mapping `map` made; nothing refers to it after this
        // (every reference borrows `self`).
        unsafe {
            libc::munmap(self.words.as_ptr().cast(), SIZE);
        }
        if let Some(p) = &self.owned {
            let _ = std::fs::remove_file(p);
        }
    }
}

fn futex_wait(word: &AtomicU32, seen: u32, timeout: Duration) -> Wake {
    let ts = libc::timespec {
        tv_sec: timeout.as_secs().min(i32::MAX as u64) as libc::time_t,
        tv_nsec: timeout.subsec_nanos() as libc::c_long,
    };
    // SAFETY: FUTEX_WAIT (shared: the word may be mapped by other processes) reads the
    // aligned u32 behind `word`, valid for the call, and the timespec we own; it blocks
    // at most `timeout` (relative, CLOCK_MONOTONIC).
    let r = unsafe {
        libc::syscall(
            libc::SYS_futex,
            word.as_ptr(),
            libc::FUTEX_WAIT,
            seen,
            &ts as *const libc::timespec,
            std::ptr::null::<u32>(),
            0u32,
        )
    };
    if r == 0 {
        return Wake::Woken;
    }
    match std::io::Error::last_os_error().raw_os_error() {
        Some(libc::ETIMEDOUT) => Wake::TimedOut,
        Some(libc::EINTR) => Wake::Interrupted,
        // EAGAIN: the word no longer held `seen`
        _ => Wake::Woken,
    }
}

fn futex_wake(word: &AtomicU32, n: i32) {
    // SAFETY: FUTEX_WAKE only looks up waiters on the address of `word` (valid for the
    // call); it reads and writes no memory of ours.
    unsafe {
        libc::syscall(
            libc::SYS_futex,
            word.as_ptr(),
            libc::FUTEX_WAKE,
            n,
            std::ptr::null::<libc::timespec>(),
            std::ptr::null::<u32>(),
            0u32,
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Arc;
    use std::time::Instant;

    fn prefix(tag: &str) -> String {
        crate::new_prefix(std::process::id(), tag.len() as u64 ^ 0x5eed)
    }

    #[test]
    fn created_exclusively_0600_removed_on_drop() {
        let p = prefix("create");
        let b = Barrier::create(&p, 1).unwrap();
        let m = std::fs::symlink_metadata(path(&p)).unwrap();
        assert_eq!(m.mode() & 0o777, 0o600);
        assert_eq!(m.len(), SIZE as u64);
        assert!(Barrier::create(&p, 1).is_err(), "a second creation must fail");
        assert!(
            crate::cleanup::leftovers(&p).contains(&path(&p)),
            "the run clean-up must find it"
        );
        let v = Barrier::open(&p).unwrap();
        drop(v);
        assert!(path(&p).exists(), "a vehicle's mapping does not remove it");
        drop(b);
        assert!(!path(&p).exists());
        assert!(Barrier::open(&p).unwrap_err().is_not_found());
    }

    #[test]
    fn open_refuses_what_is_not_the_runs() {
        let p = prefix("refuse");
        let f = path(&p);
        std::fs::write(&f, vec![0u8; SIZE]).unwrap();
        std::fs::set_permissions(&f, std::os::unix::fs::PermissionsExt::from_mode(0o600)).unwrap();
        assert!(
            matches!(Barrier::open(&p), Err(BarrierError::Foreign { .. })),
            "no magic"
        );
        std::fs::set_permissions(&f, std::os::unix::fs::PermissionsExt::from_mode(0o644)).unwrap();
        assert!(matches!(Barrier::open(&p), Err(BarrierError::Foreign { .. })), "mode");
        std::fs::write(&f, vec![0u8; 10]).unwrap();
        std::fs::set_permissions(&f, std::os::unix::fs::PermissionsExt::from_mode(0o600)).unwrap();
        assert!(matches!(Barrier::open(&p), Err(BarrierError::Foreign { .. })), "size");
        std::fs::remove_file(&f).unwrap();
        std::os::unix::fs::symlink("/dev/null", &f).unwrap();
        assert!(Barrier::open(&p).is_err(), "a link is never followed");
        assert!(Barrier::create(&p, 1).is_err(), "nor created through");
        std::fs::remove_file(&f).unwrap();
    }

    /// The world's loop of one tick against `n` waiter threads, each its own mapping.
    #[test]
    fn one_release_wakes_every_waiter_and_the_last_arrival_wakes_the_world() {
        let p = prefix("ticks");
        let world = Barrier::create(&p, 1).unwrap();
        let n = 8;
        let ticks = 200u32;
        let replies = Arc::new(AtomicU32::new(0));
        let mut kids = Vec::new();
        for _ in 0..n {
            let v = Barrier::open(&p).unwrap();
            let replies = Arc::clone(&replies);
            kids.push(std::thread::spawn(move || {
                let mut seen = 0;
                let mut steps = 0;
                loop {
                    let g = v.generation(0);
                    if g == seen {
                        v.wait_generation(0, g, Duration::from_secs(5));
                        continue;
                    }
                    seen = g;
                    if v.stopping() {
                        return steps;
                    }
                    // the "reply" goes out before the arrival
                    replies.fetch_add(1, Ordering::AcqRel);
                    v.arrive(0);
                    steps += 1;
                }
            }));
        }
        let mut wakes = 0u64;
        for k in 1..=ticks {
            world.begin(n);
            world.release();
            loop {
                let d = world.done();
                // the data decides, the word only wakes
                if replies.load(Ordering::Acquire) == k * n {
                    break;
                }
                if world.wait_done(d, Duration::from_secs(5)) == Wake::TimedOut {
                    panic!("tick {k}: no wake-up");
                }
                wakes += 1;
            }
        }
        world.stop();
        for k in kids {
            assert_eq!(k.join().unwrap(), ticks);
        }
        // at most a wake-up per arrival; with a barrier, far fewer
        assert!(wakes <= u64::from(ticks * n), "{wakes}");
    }

    #[test]
    fn with_groups_the_arrival_of_all_groups_but_one_wakes_the_world_early() {
        assert_eq!(early_for(256, 4), 192);
        assert_eq!(early_for(255, 4), 192);
        assert_eq!(early_for(130, 2), 65);
        assert_eq!(early_for(3, 4), 3, "below one a group: the last arrival");
        assert_eq!(early_for(256, 1), 0, "one group: none");
        assert_eq!(early_for(0, 4), 0);
        for (groups, target, wakers) in [(4, 8u32, vec![6u32, 8, 9]), (1, 8, vec![8, 9]), (2, 5, vec![3, 5, 9])] {
            let p = prefix(&format!("early-{groups}"));
            let world = Barrier::create(&p, groups).unwrap();
            let v = Barrier::open(&p).unwrap();
            // two ticks: the early arrival is set afresh by each begin
            for _ in 0..2 {
                world.begin(target);
                let woke: Vec<u32> = (1..=target + 1).filter(|_| v.arrive(0)).collect();
                let want: Vec<u32> = wakers.iter().copied().filter(|&k| k != 9).chain([target + 1]).collect();
                assert_eq!(woke, want, "{groups} groups, target {target}");
            }
            // scribbled words: a wrapped count does not pass for the early arrival of a
            // barrier without one, a scribbled early word only moves a wake-up
            world.begin(target);
            world.done_word().store(u32::MAX, Ordering::Release);
            assert!(!v.arrive(0), "a wrapped count is no early arrival");
            world.early_word().store(2, Ordering::Release);
            assert!(!v.arrive(0) && v.arrive(0), "the arrival the scribbled word names");
        }
    }

    #[test]
    fn each_arrival_is_marked_for_its_vehicle_until_the_next_tick_begins() {
        let p = prefix("marks");
        let world = Barrier::create(&p, 1).unwrap();
        let v = Barrier::open(&p).unwrap();
        world.begin(3);
        for i in [0u16, 63, 64, 1024] {
            assert!(!world.arrived(i));
            v.arrive(i);
            assert!(world.arrived(i), "vehicle {i}");
        }
        assert!(!world.arrived(1) && !world.arrived(65) && !world.arrived(1023));
        // (an index past the bits marks nothing and reads as not arrived)
        v.arrive(5000);
        assert!(!world.arrived(5000));
        world.begin(3);
        assert!(
            ![0u16, 63, 64, 1024].iter().any(|&i| world.arrived(i)),
            "begin clears the marks"
        );
    }

    #[test]
    fn a_missing_arrival_times_out_and_a_late_one_only_wakes_early() {
        let p = prefix("late");
        let world = Barrier::create(&p, 1).unwrap();
        let v = Barrier::open(&p).unwrap();
        world.begin(2);
        // nobody arrives: the wait ends at its timeout
        let t = Instant::now();
        assert_eq!(world.wait_done(world.done(), Duration::from_millis(20)), Wake::TimedOut);
        assert!(t.elapsed() >= Duration::from_millis(20));
        // one arrival of two does not wake (it counts), a changed word returns at once
        let d = world.done();
        v.arrive(0);
        assert_eq!(world.done(), d + 1);
        assert_eq!(world.wait_done(d, Duration::from_secs(5)), Wake::Woken);
        // a late arrival of an earlier tick (done past target) and scribbles: every wait
        // still ends, by a wake-up or its timeout
        world.begin(1);
        v.arrive(0);
        v.arrive(0);
        world.done_word().store(u32::MAX, Ordering::Release);
        v.arrive(0);
        assert_eq!(world.done(), 0, "wrapped");
        assert_eq!(world.wait_done(7, Duration::from_secs(5)), Wake::Woken);
        world.target_word().store(u32::MAX, Ordering::Release);
        let d = world.done();
        assert_eq!(world.wait_done(d, Duration::from_millis(10)), Wake::TimedOut);
        // a waiter woken across threads by an arrival that reaches the target
        world.begin(1);
        let d = world.done();
        std::thread::scope(|s| {
            s.spawn(|| v.arrive(0));
            let mut r = world.wait_done(d, Duration::from_secs(5));
            while r == Wake::Interrupted {
                r = world.wait_done(d, Duration::from_secs(5));
            }
            assert_eq!(r, Wake::Woken);
        });
        // generation waits end on a release, or at their timeout
        let g = v.generation(0);
        assert_eq!(v.wait_generation(0, g, Duration::from_millis(5)), Wake::TimedOut);
        world.release();
        assert_eq!(v.wait_generation(0, g, Duration::from_secs(5)), Wake::Woken);
        assert!(!v.stopping());
        world.stop();
        assert!(v.stopping());
    }

    #[test]
    fn groups_for_the_run_size() {
        assert_eq!(groups_for(1), 1);
        assert_eq!(groups_for(64), 1);
        assert_eq!(groups_for(127), 1);
        assert_eq!(groups_for(128), 2);
        assert_eq!(groups_for(256), 4);
        assert_eq!(groups_for(100_000), MAX_GROUPS);
    }

    /// A release wakes its own group's waiters only, each group its own word; the number
    /// of groups travels in the file, clamped when scribbled.
    #[test]
    fn a_release_wakes_its_group_and_no_other() {
        let p = prefix("groups-release");
        let world = Barrier::create(&p, 3).unwrap();
        let v = Barrier::open(&p).unwrap();
        assert_eq!(v.groups(), 3);
        assert_eq!(
            (v.group_of(0), v.group_of(1), v.group_of(2), v.group_of(4)),
            (0, 1, 2, 1)
        );
        let seen: Vec<u32> = (0..3).map(|g| v.generation(g)).collect();
        world.release_group(1);
        assert_eq!(v.generation(1), seen[1].wrapping_add(1));
        assert_eq!(v.generation(0), seen[0], "group 0 was not released");
        assert_eq!(v.generation(2), seen[2], "group 2 was not released");
        // a waiter of group 1 that read the old generation returns at once; one of group 2
        // sleeps its whole timeout
        assert_eq!(v.wait_generation(1, seen[1], Duration::from_secs(5)), Wake::Woken);
        assert_eq!(v.wait_generation(2, seen[2], Duration::from_millis(20)), Wake::TimedOut);
        // a sleeping waiter of group 2 is woken by group 2's release, across threads
        std::thread::scope(|s| {
            let waiter = s.spawn(|| {
                let g = v.generation(2);
                let mut r = v.wait_generation(2, g, Duration::from_secs(5));
                while r == Wake::Interrupted {
                    r = v.wait_generation(2, g, Duration::from_secs(5));
                }
                r
            });
            // (until it has slept: a release before its read would leave it nothing to see)
            while !waiter.is_finished() {
                world.release_group(2);
                std::thread::sleep(Duration::from_millis(1));
            }
            assert_eq!(waiter.join().unwrap(), Wake::Woken);
        });
        // release() wakes every group
        let seen: Vec<u32> = (0..MAX_GROUPS).map(|g| v.generation(g)).collect();
        world.release();
        for (g, s) in seen.iter().enumerate() {
            assert_eq!(v.generation(g), s.wrapping_add(1), "group {g}");
        }
        // the figure is untrusted: a scribbled one is clamped
        world.w().head.0[1].store(0, Ordering::Relaxed);
        assert_eq!(v.groups(), 1);
        world.w().head.0[1].store(u32::MAX, Ordering::Relaxed);
        assert_eq!(v.groups(), MAX_GROUPS);
        assert!(v.group_of(u16::MAX) < MAX_GROUPS);
        drop(v);
        drop(world);
        // created with too many or none: clamped
        assert_eq!(Barrier::create(&p, 0).unwrap().groups(), 1);
        assert_eq!(Barrier::create(&p, 99).unwrap().groups(), MAX_GROUPS);
    }
}
