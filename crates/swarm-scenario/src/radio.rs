//! The radio figures of a scenario: per link class (`[radio.uav_to_ugv]`,
//! `[radio.ugv_to_ugv]`), per ordered pair of vehicles (`[[radio.pairs]]`) and network
//! partitions in time windows (`[[radio.partitions]]`). The vocabulary is tc-netem's where
//! it applies (`delay TIME JITTER distribution`, `loss random`, `loss gemodel p r 1-h 1-k`,
//! `duplicate`, `reorder`); every field is optional and its default means "no impairment"
//! (except `delay_s`, 0.1 s as before).
//!
//! ```toml
//! [radio.ugv_to_ugv]
//! delay_s = 0.1             # fixed part of the delay (netem TIME)
//! jitter_s = 0.02           # netem JITTER: half-width (uniform) or sigma (normal, pareto)
//! distribution = "normal"   # "uniform" (default), "normal" or "pareto"
//! loss = 0.01               # Bernoulli loss (netem `loss random`)
//! burst_p = 0.01            # Gilbert–Elliott (netem `loss gemodel p r 1-h 1-k`): P(good → bad)
//! burst_r = 0.3             # P(bad → good)
//! burst_loss_bad = 1.0      # netem 1-h: loss probability in the bad state
//! burst_loss_good = 0.0     # netem 1-k: loss probability in the good state
//! duplicate = 0.01          # probability that a second copy is delivered too
//! reorder = 0.05            # probability that a message skips its delay
//! rate_msgs_per_s = 5.0     # token-bucket cap per ordered pair (default inf: none)
//! rate_burst_msgs = 2.0     # bucket depth (default 1)
//! range_m = 40.0            # beyond this ground distance everything is lost (default inf)
//! range_start_m = 25.0      # loss rises smoothly from here to range_m (default: hard cut-off)
//!
//! [[radio.pairs]]           # overrides for one ordered pair (any of the fields above)
//! from = "ugv-0"
//! to = "ugv-2"
//! loss = 0.5
//!
//! [[radio.partitions]]      # in [start_s, end_s) the groups cannot hear each other
//! start_s = 20.0
//! end_s = 30.0
//! groups = [["uav-0", "ugv-0", "ugv-1"], ["ugv-2", "ugv-3"]]
//! ```
//!
//! The semantics (order of the impairments, what each counter counts) are documented in
//! `swarm_world::radio`.

use serde::{Deserialize, Serialize};
use swarm_model::radio::LinkClass;
use swarm_model::VehicleId;

/// The shape parameter α of the Pareto delay distribution (netem's table is a Pareto too;
/// α = 3 has a finite variance, so `jitter_s` can be its standard deviation).
pub const PARETO_SHAPE: f64 = 3.0;

/// The distribution of the random part of the delay (netem's `distribution`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum DelayDistribution {
    /// `delay_s + jitter_s·U(−1, 1)`: uniform on [delay_s − jitter_s, delay_s + jitter_s].
    #[default]
    Uniform,
    /// `delay_s + jitter_s·N(0, 1)`: mean delay_s, standard deviation jitter_s.
    Normal,
    /// `delay_s + jitter_s·(Y − μ)/σ` with Y ~ Pareto(x_m = 1, α = [`PARETO_SHAPE`]), μ, σ its
    /// mean and standard deviation: mean delay_s, standard deviation jitter_s, a long tail
    /// upwards and nothing below `delay_s − jitter_s/√3`.
    Pareto,
}

/// The figures of a link, declared once: each row gives the field, its type, its default
/// (which means "no impairment", except `delay_s`) and its check. From this table come
/// [`LinkConfig`] (a link class's figures), [`PairConfig`] (an ordered pair's overrides:
/// every figure optional), [`LinkConfig::with`] and the per-figure part of
/// [`LinkConfig::validate`]. A new impairment is one row here, its decision in
/// `swarm_world::radio::Radio::send_copy` and its counter in `swarm_world::radio::LinkStats`.
macro_rules! link_figures {
    ($( $(#[$doc:meta])* $name:ident : $ty:ty = $default:expr, $check:ident; )*) => {
        /// Delay and impairments of one link class (or of one ordered pair, after its
        /// overrides).
        #[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
        #[serde(deny_unknown_fields, default)]
        pub struct LinkConfig {
            $( $(#[$doc])* pub $name: $ty, )*
            /// Where the loss curve starts (0 < range_start_m ≤ range_m): the loss
            /// probability rises smoothly from 0 here to 1 at `range_m`; unset = a hard
            /// cut-off at `range_m`.
            #[serde(skip_serializing_if = "Option::is_none")]
            pub range_start_m: Option<f64>,
        }

        impl Default for LinkConfig {
            fn default() -> Self {
                Self {
                    $( $name: $default, )*
                    range_start_m: None,
                }
            }
        }

        /// Overrides of the class figures for one ordered pair of vehicles (`from` →
        /// `to`); every field left out keeps the class's figure. (`range_start_m` can be
        /// set, not unset: set it to `range_m` for a hard cut-off.)
        #[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
        #[serde(deny_unknown_fields)]
        pub struct PairConfig {
            /// Sender, e.g. "uav-0" or "ugv-3".
            pub from: String,
            /// Recipient.
            pub to: String,
            $(
                #[serde(default, skip_serializing_if = "Option::is_none")]
                pub $name: Option<$ty>,
            )*
            #[serde(default, skip_serializing_if = "Option::is_none")]
            pub range_start_m: Option<f64>,
        }

        impl LinkConfig {
            /// These figures with the overrides of `o` applied.
            pub fn with(&self, o: &PairConfig) -> LinkConfig {
                LinkConfig {
                    $( $name: o.$name.unwrap_or(self.$name), )*
                    range_start_m: o.range_start_m.or(self.range_start_m),
                }
            }

            /// Each figure's own check (the table's last column).
            fn check_figures(&self, prefix: &str) -> Result<(), RadioError> {
                $( check::$check(format!("{prefix}.{}", stringify!($name)), self.$name)?; )*
                Ok(())
            }
        }
    };
}

/// The checks of the figure table.
mod check {
    use super::{err, DelayDistribution, RadioError};

    pub fn non_negative(field: String, v: f64) -> Result<(), RadioError> {
        if v >= 0.0 && v.is_finite() {
            Ok(())
        } else {
            err(field, format!("must be a finite number ≥ 0, got {v}"))
        }
    }

    pub fn probability(field: String, v: f64) -> Result<(), RadioError> {
        if (0.0..=1.0).contains(&v) {
            Ok(())
        } else {
            err(field, format!("must be a probability in [0, 1], got {v}"))
        }
    }

    pub fn positive_or_inf(field: String, v: f64) -> Result<(), RadioError> {
        if v > 0.0 {
            Ok(())
        } else {
            err(field, format!("must be > 0 (inf for none), got {v}"))
        }
    }

    pub fn at_least_one(field: String, v: f64) -> Result<(), RadioError> {
        if v >= 1.0 && v.is_finite() {
            Ok(())
        } else {
            err(field, format!("must be a finite number ≥ 1, got {v}"))
        }
    }

    pub fn any(_field: String, _v: DelayDistribution) -> Result<(), RadioError> {
        Ok(())
    }
}

link_figures! {
    /// Fixed part of the delay (netem `delay TIME`).
    delay_s: f64 = 0.1, non_negative;
    /// Random part of the delay (netem JITTER): the half-width of the uniform, the standard
    /// deviation of the normal and the Pareto. The total delay is clipped at 0.
    jitter_s: f64 = 0.0, non_negative;
    distribution: DelayDistribution = DelayDistribution::Uniform, any;
    /// Bernoulli loss probability in [0, 1] (netem `loss random`).
    loss: f64 = 0.0, probability;
    /// Gilbert–Elliott burst loss (netem `loss gemodel p r 1-h 1-k`), one chain per link
    /// class and ordered pair, starting in the good state: P(good → bad) per message.
    burst_p: f64 = 0.0, probability;
    /// P(bad → good) per message (netem r); the mean bad run lasts 1/r messages.
    burst_r: f64 = 1.0, probability;
    /// Loss probability in the bad state (netem 1-h).
    burst_loss_bad: f64 = 1.0, probability;
    /// Loss probability in the good state (netem 1-k).
    burst_loss_good: f64 = 0.0, probability;
    /// Probability that a delivered message is delivered twice (the copy draws its own delay).
    duplicate: f64 = 0.0, probability;
    /// Probability that a message skips its delay (netem `reorder`): it arrives at its send
    /// time, i.e. at the next control tick, overtaking what is still in flight.
    reorder: f64 = 0.0, probability;
    /// Send-rate cap of the ordered pair in messages per second (token bucket); `inf` = none.
    rate_msgs_per_s: f64 = f64::INFINITY, positive_or_inf;
    /// Depth of the token bucket in messages (≥ 1): how many may go back to back.
    rate_burst_msgs: f64 = 1.0, at_least_one;
    /// Ground distance beyond which every message is lost; `inf` = unlimited.
    range_m: f64 = f64::INFINITY, positive_or_inf;
}

/// A network partition: from `start_s` (inclusive) to `end_s` (exclusive), in send time,
/// messages between vehicles of different groups are lost. Vehicles of the same group hear
/// each other; a vehicle in no group is unaffected (hears and is heard by everyone).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Partition {
    #[serde(default)]
    pub start_s: f64,
    #[serde(default = "infinity")]
    pub end_s: f64,
    /// Groups of vehicle names ("uav-0", "ugv-1", …); a vehicle may be in one group only.
    pub groups: Vec<Vec<String>>,
}

fn infinity() -> f64 {
    f64::INFINITY
}

/// All radio figures of a scenario.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct RadioConfig {
    pub uav_to_ugv: LinkConfig,
    pub ugv_to_ugv: LinkConfig,
    /// Per ordered pair overrides of the class figures (the class is the sender's).
    pub pairs: Vec<PairConfig>,
    pub partitions: Vec<Partition>,
    /// The size of the opaque block of a user radio message (bytes, at most
    /// [`swarm_model::radio::USER_PAYLOAD_MAX`]); 0: user messages are refused.
    pub user_payload_bytes: usize,
}

/// A radio figure that does not validate: the field (e.g. `radio.ugv_to_ugv.jitter_s`)
/// and what is wrong with it.
#[derive(Debug, Clone, PartialEq)]
pub struct RadioError {
    pub field: String,
    pub message: String,
}

fn err<T>(field: String, message: String) -> Result<T, RadioError> {
    Err(RadioError { field, message })
}

impl LinkConfig {
    /// Checks the figures; `prefix` names the table in errors (e.g. `radio.ugv_to_ugv`).
    pub fn validate(&self, prefix: &str) -> Result<(), RadioError> {
        let f = |name: &str| format!("{prefix}.{name}");
        self.check_figures(prefix)?;
        if let Some(s) = self.range_start_m {
            if !(s > 0.0 && s <= self.range_m && self.range_m.is_finite()) {
                return err(
                    f("range_start_m"),
                    format!(
                        "must be > 0 and ≤ a finite range_m (range_m = {}), got {s}",
                        self.range_m
                    ),
                );
            }
        }
        Ok(())
    }
}

/// The dense vehicle index (UAV 0, `ugv-k` k + 1) of `name` in a scenario of `n_ugvs` UGVs.
pub fn vehicle_index(name: &str, n_ugvs: usize) -> Option<u16> {
    match VehicleId::parse(name)? {
        VehicleId::Uav => Some(0),
        VehicleId::Ugv(k) if (k as usize) < n_ugvs => Some(k + 1),
        VehicleId::Ugv(_) => None,
    }
}

impl RadioConfig {
    /// The figures of link class `c`.
    pub fn class(&self, c: LinkClass) -> &LinkConfig {
        match c {
            LinkClass::UavToUgv => &self.uav_to_ugv,
            LinkClass::UgvToUgv => &self.ugv_to_ugv,
        }
    }

    /// Checks every figure, the vehicle names (against `n_ugvs`) and the windows.
    pub fn validate(&self, n_ugvs: usize) -> Result<(), RadioError> {
        if self.user_payload_bytes > swarm_model::radio::USER_PAYLOAD_MAX {
            return err(
                "radio.user_payload_bytes".into(),
                format!(
                    "must be at most {} bytes (the block a radio message carries), got {}",
                    swarm_model::radio::USER_PAYLOAD_MAX,
                    self.user_payload_bytes
                ),
            );
        }
        self.uav_to_ugv.validate("radio.uav_to_ugv")?;
        self.ugv_to_ugv.validate("radio.ugv_to_ugv")?;
        let name_ok = |field: String, name: &str| match vehicle_index(name, n_ugvs) {
            Some(i) => Ok(i),
            None => err(
                field,
                format!(
                    "`{name}` is not a vehicle of this scenario (uav-0, ugv-0 … ugv-{})",
                    n_ugvs.saturating_sub(1)
                ),
            ),
        };
        let mut seen = Vec::with_capacity(self.pairs.len());
        for (i, p) in self.pairs.iter().enumerate() {
            let prefix = format!("radio.pairs[{i}]");
            let from = name_ok(format!("{prefix}.from"), &p.from)?;
            let to = name_ok(format!("{prefix}.to"), &p.to)?;
            if from == to {
                return err(
                    format!("{prefix}.to"),
                    format!("a vehicle does not send to itself ({})", p.to),
                );
            }
            if let Some(j) = seen.iter().position(|&x| x == (from, to)) {
                return err(
                    format!("{prefix}.from"),
                    format!("{} → {} is already overridden by radio.pairs[{j}]", p.from, p.to),
                );
            }
            seen.push((from, to));
            let class = if from == 0 { &self.uav_to_ugv } else { &self.ugv_to_ugv };
            class.with(p).validate(&prefix)?;
        }
        for (i, w) in self.partitions.iter().enumerate() {
            let prefix = format!("radio.partitions[{i}]");
            if !(w.start_s >= 0.0 && w.start_s.is_finite()) {
                return err(
                    format!("{prefix}.start_s"),
                    format!("must be a finite number ≥ 0, got {}", w.start_s),
                );
            }
            if w.end_s.is_nan() || w.end_s <= w.start_s {
                return err(
                    format!("{prefix}.end_s"),
                    format!("must be after start_s = {}, got {}", w.start_s, w.end_s),
                );
            }
            if w.groups.is_empty() {
                return err(format!("{prefix}.groups"), "needs at least one group".into());
            }
            let mut members: Vec<(u16, usize)> = Vec::new();
            for (g, group) in w.groups.iter().enumerate() {
                for (k, name) in group.iter().enumerate() {
                    let field = format!("{prefix}.groups[{g}][{k}]");
                    let v = name_ok(field.clone(), name)?;
                    if let Some(&(_, other)) = members.iter().find(|(x, _)| *x == v) {
                        return err(field, format!("`{name}` is already in groups[{other}]"));
                    }
                    members.push((v, g));
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<RadioConfig, String> {
        toml::from_str(text).map_err(|e| e.to_string())
    }

    #[test]
    fn the_old_shape_still_parses_and_means_no_impairment() {
        let r = parse("[uav_to_ugv]\ndelay_s = 0.5\nloss = 0.0\n[ugv_to_ugv]\ndelay_s = 0.1\n").expect("parses");
        assert_eq!(
            r.uav_to_ugv,
            LinkConfig {
                delay_s: 0.5,
                ..LinkConfig::default()
            }
        );
        assert_eq!(r.ugv_to_ugv, LinkConfig::default());
        assert!(r.pairs.is_empty() && r.partitions.is_empty());
        r.validate(3).expect("valid");
    }

    #[test]
    fn the_full_shape_parses_validates_and_round_trips() {
        let text = r#"
[ugv_to_ugv]
delay_s = 0.1
jitter_s = 0.02
distribution = "pareto"
loss = 0.01
burst_p = 0.01
burst_r = 0.3
burst_loss_bad = 1.0
burst_loss_good = 0.0
duplicate = 0.01
reorder = 0.05
rate_msgs_per_s = 5.0
rate_burst_msgs = 2.0
range_m = 40.0
range_start_m = 25.0

[[pairs]]
from = "ugv-0"
to = "ugv-2"
loss = 0.5
distribution = "normal"

[[partitions]]
start_s = 20.0
end_s = 30.0
groups = [["uav-0", "ugv-0", "ugv-1"], ["ugv-2"]]
"#;
        let r = parse(text).expect("parses");
        r.validate(3).expect("valid");
        let l = r.ugv_to_ugv.with(&r.pairs[0]);
        assert_eq!(l.loss, 0.5);
        assert_eq!(l.distribution, DelayDistribution::Normal);
        assert_eq!(l.range_start_m, Some(25.0));
        assert_eq!(l.jitter_s, 0.02);
        let back = parse(&toml::to_string_pretty(&r).expect("serialises")).expect("round trip");
        assert_eq!(back, r);
        let back = parse(&toml::to_string_pretty(&RadioConfig::default()).expect("serialises")).expect("defaults");
        assert_eq!(back, RadioConfig::default());
    }

    #[test]
    fn errors_name_the_field() {
        let field = |text: &str, n| match parse(text) {
            Ok(r) => r.validate(n).expect_err("must be invalid").field,
            Err(e) => panic!("{e}"),
        };
        assert_eq!(field("[ugv_to_ugv]\njitter_s = -1", 3), "radio.ugv_to_ugv.jitter_s");
        assert_eq!(field("[uav_to_ugv]\nburst_r = 1.5", 3), "radio.uav_to_ugv.burst_r");
        assert_eq!(
            field("[uav_to_ugv]\nrate_msgs_per_s = 0", 3),
            "radio.uav_to_ugv.rate_msgs_per_s"
        );
        assert_eq!(
            field("[uav_to_ugv]\nrange_m = 10\nrange_start_m = 20", 3),
            "radio.uav_to_ugv.range_start_m"
        );
        assert_eq!(
            field("[[pairs]]\nfrom = \"ugv-0\"\nto = \"ugv-3\"", 3),
            "radio.pairs[0].to"
        );
        assert_eq!(
            field("[[pairs]]\nfrom = \"ugv-0\"\nto = \"ugv-1\"\nrange_m = 5\n[ugv_to_ugv]\nrange_m = 50\nrange_start_m = 10", 3),
            "radio.pairs[0].range_start_m"
        );
        assert_eq!(
            field("[[pairs]]\nfrom = \"ugv-0\"\nto = \"ugv-0\"", 3),
            "radio.pairs[0].to"
        );
        assert_eq!(
            field("[[partitions]]\nstart_s = 5\nend_s = 5\ngroups = [[\"ugv-0\"]]", 3),
            "radio.partitions[0].end_s"
        );
        assert_eq!(
            field("[[partitions]]\ngroups = [[\"ugv-0\"], [\"ugv-1\", \"ugv-0\"]]", 3),
            "radio.partitions[0].groups[1][1]"
        );
        assert_eq!(
            field("[[partitions]]\ngroups = [[\"ugv-0\"], [\"robot-1\"]]", 3),
            "radio.partitions[0].groups[1][0]"
        );
        let e = parse("[ugv_to_ugv]\njiter_s = 0.1").expect_err("unknown field");
        assert!(e.contains("jiter_s"), "{e}");
        let e = parse("[ugv_to_ugv]\ndistribution = \"cauchy\"").expect_err("unknown distribution");
        assert!(e.contains("cauchy"), "{e}");
    }
}
