//! Every timeout and grace period of a run, in one place: the world, the vehicles and the
//! supervisor take them from here.

use std::time::Duration;

/// How long the world waits for every vehicle to connect at start-up.
pub const VEHICLES_CONNECT: Duration = Duration::from_secs(20);
/// How long a vehicle started by hand looks for the world's services.
pub const WORLD_CONNECT: Duration = Duration::from_secs(3);
/// How long a vehicle started by the supervisor looks for the world's services.
pub const WORLD_CONNECT_SUPERVISED: Duration = Duration::from_secs(10);
/// Lockstep: how long the world waits for a vehicle's answer before it records a missed
/// deadline and goes on without it.
pub const REPLY_DEADLINE: Duration = Duration::from_secs(2);
/// How long a restarted vehicle gets to connect again.
pub const REJOIN: Duration = Duration::from_secs(15);
/// The longest a blocking wait sleeps before it looks at the shutdown flag again.
pub const SHUTDOWN_POLL: Duration = Duration::from_millis(100);
/// How long the supervisor waits for the world to report that it created the services.
pub const WORLD_READY: Duration = Duration::from_secs(20);
/// How long the supervisor waits for the world to report that every vehicle is connected.
pub const ALL_RUNNING: Duration = Duration::from_secs(30);
/// How long processes get to exit by themselves after a stop (world flushes its results,
/// vehicles see their stop event) before they are killed.
pub const STOP_GRACE: Duration = Duration::from_millis(1500);
/// A vehicle that exited 0 before the world said `done`: how long the `done` line may
/// take through the pipe before the exit counts as a failure.
pub const CLEAN_EXIT_GRACE: Duration = Duration::from_secs(1);
/// The supervisor's watch loop period.
pub const WATCH_PERIOD: Duration = Duration::from_millis(10);
/// The pauses before each pass of an orphaned world's clean-up of its run's files.
pub const ORPHAN_CLEANUP_PASSES: [Duration; 3] = [
    Duration::from_millis(200),
    Duration::from_millis(300),
    Duration::from_millis(700),
];
/// How often a process that waits for another to appear or go looks again (services being
/// created, children exiting, the world's next line).
pub const RETRY: Duration = Duration::from_millis(20);
/// The same, where a few ms matter (a world waiting for its vehicles, a supervisor
/// waiting for its children to exit).
pub const RETRY_FAST: Duration = Duration::from_millis(5);
/// Lockstep: the longest a vehicle blocks on its input event before it looks at its
/// shutdown flag and at the world's pid again.
pub const VEHICLE_WAIT: Duration = Duration::from_millis(200);
/// The last part of a realtime vehicle's wait before its step is slept, not waited on an
/// event (whose timeout counts in kernel ticks of 4 ms here).
pub const SLEEP_MARGIN: Duration = Duration::from_millis(5);
/// A realtime vehicle whose step starts later than this after its timer (it waited for
/// the world's sample, or it was held back) takes the next one a period after this one.
pub const PHASE_LOCK: Duration = Duration::from_millis(1);
/// How long `swarm top` waits for live status to appear.
pub const TOP_APPEAR: Duration = Duration::from_secs(10);
/// The longest the clean-up waits for iceoryx2's own removal of a run's dead nodes before
/// it removes their files directly.
pub const IOX_CLEANUP: Duration = Duration::from_secs(1);
/// How old an empty node directory of this user's root must be before a run's start-up
/// removes it as a leftover.
pub const STALE_NODE_DIR: Duration = Duration::from_secs(60);
