//! A progress bar on the terminal for runs longer than a second (sim time against the
//! time limit), wrapped around the observer that writes the results.

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::time::{Duration, Instant};
use swarm_scenario::Scenario;
use swarm_world::stepper::Observer;
use swarm_world::TrajectoryRow;
use swarm_world::World;

pub struct Progress<'a> {
    inner: &'a mut dyn Observer,
    bar: Option<ProgressBar>,
    started: Instant,
    quiet: bool,
    limit_s: f64,
}

impl<'a> Progress<'a> {
    pub fn new(s: &Scenario, quiet: bool, inner: &'a mut dyn Observer) -> Self {
        Self {
            inner,
            bar: None,
            started: Instant::now(),
            quiet,
            limit_s: s.time.time_limit_s,
        }
    }

    /// Shows sim time `t_s` (called often; draws at most ~10 times a second).
    pub fn update(&mut self, t_s: f64, phase: &str) {
        if self.quiet {
            return;
        }
        if self.bar.is_none() && self.started.elapsed() > Duration::from_secs(1) {
            let b = ProgressBar::with_draw_target(
                Some((self.limit_s * 10.0) as u64),
                ProgressDrawTarget::stderr_with_hz(10),
            );
            b.set_style(
                ProgressStyle::with_template(
                    "{spinner} sim {msg} [{bar:30}] {percent}% of the time limit, {elapsed} wall",
                )
                .unwrap_or_else(|_| ProgressStyle::default_bar())
                .progress_chars("=> "),
            );
            self.bar = Some(b);
        }
        if let Some(b) = &self.bar {
            b.set_position((t_s * 10.0) as u64);
            b.set_message(format!("{t_s:.1} s {phase}"));
        }
    }

    pub fn finish(&self) {
        if let Some(b) = &self.bar {
            b.finish_and_clear();
        }
    }
}

impl Observer for Progress<'_> {
    fn rows(&mut self, rows: &[TrajectoryRow]) -> std::io::Result<()> {
        self.inner.rows(rows)
    }
    fn tick(&mut self, world: &World) {
        if world.tick().is_multiple_of(25) {
            self.update(world.t_s(), "");
        }
    }
}
