//! Quadrotor UAV model and cascaded PID controller.
//!
//! Equations follow Ulun (2013), *UAV Based Group Coordination of UGVs*
//! (thesis, chapter 2):
//!
//! * (2.20) translational dynamics in the world frame (Z up),
//! * (2.21) rotational dynamics on the Euler angles φ (roll), θ (pitch),
//!   ψ (yaw), with the gyroscopic rotor term written in Bouabdallah's
//!   dimensionally consistent form (see [`derivative`]),
//! * (2.22) the map from the four rotor speeds to the inputs
//!   `U_Z, U_φ, U_θ, U_ψ` and the residual rotor speed `Ω`,
//! * (2.26) the inner attitude PID loop,
//! * (2.28) the outer position PID loop (with an added reference
//!   acceleration feedforward),
//! * (2.30) the inversion from desired accelerations to thrust and desired
//!   roll/pitch for a constant desired yaw.
//!
//! Physical parameters default to the OS4 quadrotor of Bouabdallah &
//! Siegwart, "Full Control of a Quadrotor", IROS 2007.
//!
//! Rotor numbering (from (2.22)): rotors 1 and 3 lie on the body x axis
//! (pitch pair, `U_θ ∝ w3² − w1²`), rotors 2 and 4 on the body y axis (roll
//! pair, `U_φ ∝ w2² − w4²`); rotors 1/3 and 2/4 spin in opposite directions
//! (`Ω = −w1 + w2 − w3 + w4`).
//!
//! Everything here is deterministic and free of global state: the model is a
//! pure function of its arguments and the controller keeps its integrators in
//! its own struct.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// Physical parameters of the quadrotor.
///
/// The [`Default`] is the OS4 quadrotor of Bouabdallah & Siegwart, "Full
/// Control of a Quadrotor", IROS 2007 (table of model parameters), with
/// `g = 9.81 m/s²` and a rotor speed limit chosen here (see
/// [`QuadParams::max_rotor_speed_radps`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct QuadParams {
    /// Total mass `m` (kg). OS4: 0.65.
    pub mass_kg: f64,
    /// Roll inertia `Ixx` (kg m²). OS4: 7.5e-3.
    pub ixx: f64,
    /// Pitch inertia `Iyy` (kg m²). OS4: 7.5e-3.
    pub iyy: f64,
    /// Yaw inertia `Izz` (kg m²). OS4: 1.3e-2.
    pub izz: f64,
    /// Rotor (propeller + motor) inertia `Jr` (kg m²). OS4: 6e-5.
    pub rotor_inertia: f64,
    /// Arm length `L` (rotor centre to centre of mass) (m). OS4: 0.23.
    pub arm_m: f64,
    /// Thrust factor `b` (N s²): rotor thrust `= b w²`. OS4: 3.13e-5.
    pub thrust_factor: f64,
    /// Drag factor `d` (N m s²): rotor drag torque `= d w²`. OS4: 7.5e-7.
    pub drag_factor: f64,
    /// Maximum rotor speed (rad/s).
    ///
    /// Not part of the OS4 parameter table; chosen as 450 rad/s, i.e. about
    /// twice the OS4 hover speed (≈ 225.7 rad/s). Since thrust grows with
    /// `w²` this gives a thrust-to-weight ratio of ≈ 4 (`4 b w_max² ≈ 25.4 N`
    /// against `m g ≈ 6.4 N`), which leaves ample headroom for the attitude
    /// loop at the tilt limit (thrust needed at 0.35 rad tilt is only
    /// `m g / cos 0.35 ≈ 1.07 m g`) while still bounding the actuators
    /// to a physically plausible range for a sub-kilogram vehicle.
    pub max_rotor_speed_radps: f64,
    /// Gravitational acceleration `g` (m/s²).
    pub gravity_mps2: f64,
}

impl Default for QuadParams {
    fn default() -> Self {
        Self {
            mass_kg: 0.65,
            ixx: 7.5e-3,
            iyy: 7.5e-3,
            izz: 1.3e-2,
            rotor_inertia: 6e-5,
            arm_m: 0.23,
            thrust_factor: 3.13e-5,
            drag_factor: 7.5e-7,
            max_rotor_speed_radps: 450.0,
            gravity_mps2: 9.81,
        }
    }
}

/// Why a [`QuadParams`] is unusable.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum QuadParamsError {
    /// A parameter that must be finite and strictly positive is not.
    #[error("quadrotor parameter `{name}` must be finite and > 0, got {value}")]
    NotPositive {
        /// Field name.
        name: &'static str,
        /// Offending value.
        value: f64,
    },
    /// The rotors cannot lift the vehicle.
    #[error("max rotor speed {max_radps} rad/s is below hover speed {hover_radps} rad/s")]
    CannotHover {
        /// Configured maximum rotor speed.
        max_radps: f64,
        /// Speed needed to hover.
        hover_radps: f64,
    },
}

impl QuadParams {
    /// Rotor speed (rad/s) at which all four rotors together exactly balance
    /// gravity: `4 b w² = m g` (from (2.20) and (2.22) with zero attitude).
    pub fn hover_rotor_speed(&self) -> f64 {
        (self.mass_kg * self.gravity_mps2 / (4.0 * self.thrust_factor)).sqrt()
    }

    /// Checks that all parameters are finite and positive and that the
    /// vehicle can hover within its rotor speed limit.
    pub fn validate(&self) -> Result<(), QuadParamsError> {
        let fields = [
            ("mass_kg", self.mass_kg),
            ("ixx", self.ixx),
            ("iyy", self.iyy),
            ("izz", self.izz),
            ("rotor_inertia", self.rotor_inertia),
            ("arm_m", self.arm_m),
            ("thrust_factor", self.thrust_factor),
            ("drag_factor", self.drag_factor),
            ("max_rotor_speed_radps", self.max_rotor_speed_radps),
            ("gravity_mps2", self.gravity_mps2),
        ];
        for (name, value) in fields {
            if !(value.is_finite() && value > 0.0) {
                return Err(QuadParamsError::NotPositive { name, value });
            }
        }
        let hover = self.hover_rotor_speed();
        if hover > self.max_rotor_speed_radps {
            return Err(QuadParamsError::CannotHover {
                max_radps: self.max_rotor_speed_radps,
                hover_radps: hover,
            });
        }
        Ok(())
    }

    /// Largest total thrust `U_Z` the rotors can produce (N).
    pub fn max_thrust_n(&self) -> f64 {
        4.0 * self.thrust_factor * self.max_rotor_speed_radps.powi(2)
    }
}

/// Quadrotor state (world frame, Z up).
///
/// The same type also carries the time derivative of a state (see
/// [`derivative`]): then `pos` holds the velocity, `vel` the acceleration,
/// `att` the Euler angle rates and `att_rate` the Euler angle accelerations.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct QuadState {
    /// Position `(X, Y, Z)` (m).
    pub pos: Vector3<f64>,
    /// Velocity (m/s).
    pub vel: Vector3<f64>,
    /// Euler angles `(φ, θ, ψ)` = (roll, pitch, yaw) (rad).
    pub att: Vector3<f64>,
    /// Euler angle rates `(φ̇, θ̇, ψ̇)` (rad/s).
    pub att_rate: Vector3<f64>,
}

impl QuadState {
    /// `self + k · other`, component-wise (used by RK4).
    fn add_scaled(&self, other: &QuadState, k: f64) -> QuadState {
        QuadState {
            pos: self.pos + other.pos * k,
            vel: self.vel + other.vel * k,
            att: self.att + other.att * k,
            att_rate: self.att_rate + other.att_rate * k,
        }
    }
}

/// Control inputs of (2.22): total thrust and the three torques.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct QuadInputs {
    /// `U_Z` total thrust (N).
    pub u_z: f64,
    /// `U_φ` roll torque (N m).
    pub u_phi: f64,
    /// `U_θ` pitch torque (N m).
    pub u_theta: f64,
    /// `U_ψ` yaw torque (N m).
    pub u_psi: f64,
    /// `Ω = −w1 + w2 − w3 + w4`, residual rotor speed (rad/s).
    pub omega_r: f64,
}

/// Equation (2.22): rotor speeds (rad/s) to `U_Z, U_φ, U_θ, U_ψ, Ω`.
///
/// The speeds are used as given (no clamping).
pub fn inputs_from_rotors(p: &QuadParams, w: [f64; 4]) -> QuadInputs {
    let [w1, w2, w3, w4] = w;
    let (s1, s2, s3, s4) = (w1 * w1, w2 * w2, w3 * w3, w4 * w4);
    let b = p.thrust_factor;
    QuadInputs {
        u_z: b * (s1 + s2 + s3 + s4),
        u_phi: p.arm_m * b * (s2 - s4),
        u_theta: p.arm_m * b * (s3 - s1),
        u_psi: p.drag_factor * (s1 - s2 + s3 - s4),
        omega_r: -w1 + w2 - w3 + w4,
    }
}

fn clamp_rotors(p: &QuadParams, w: [f64; 4]) -> [f64; 4] {
    let max = p.max_rotor_speed_radps.max(0.0);
    w.map(|wi| wi.clamp(0.0, max))
}

/// Time derivative of the state for the given rotor speeds (rad/s)
/// (equations (2.20)–(2.22)), packed as a [`QuadState`].
///
/// Rotor speeds are used as given; [`step_rk4`] clamps them first.
///
/// Interpretation of (2.21): the thesis prints the gyroscopic term as
/// `(J_P/I)·Ω`, without a body-rate factor, which is dimensionally wrong
/// (it has units of rad/s, not rad/s²). We use the form of Bouabdallah &
/// Siegwart (IROS 2007):
///
/// ```text
/// φ̈ = (Iyy − Izz)/Ixx · θ̇ψ̇ − (Jr/Ixx) · θ̇ · Ω + U_φ/Ixx
/// θ̈ = (Izz − Ixx)/Iyy · φ̇ψ̇ + (Jr/Iyy) · φ̇ · Ω + U_θ/Iyy
/// ψ̈ = (Ixx − Iyy)/Izz · φ̇θ̇                 + U_ψ/Izz
/// ```
pub fn derivative(p: &QuadParams, s: &QuadState, rotor_radps: [f64; 4]) -> QuadState {
    let u = inputs_from_rotors(p, rotor_radps);
    let (phi, theta, psi) = (s.att.x, s.att.y, s.att.z);
    let (sphi, cphi) = phi.sin_cos();
    let (sth, cth) = theta.sin_cos();
    let (spsi, cpsi) = psi.sin_cos();
    let a = u.u_z / p.mass_kg;

    // (2.20)
    let acc = Vector3::new(
        (cphi * sth * cpsi + sphi * spsi) * a,
        (cphi * sth * spsi - sphi * cpsi) * a,
        (cphi * cth) * a - p.gravity_mps2,
    );

    // (2.21), gyroscopic term after Bouabdallah (see doc comment).
    let (dphi, dth, dpsi) = (s.att_rate.x, s.att_rate.y, s.att_rate.z);
    let ang_acc = Vector3::new(
        (p.iyy - p.izz) / p.ixx * dth * dpsi - p.rotor_inertia / p.ixx * dth * u.omega_r + u.u_phi / p.ixx,
        (p.izz - p.ixx) / p.iyy * dphi * dpsi + p.rotor_inertia / p.iyy * dphi * u.omega_r + u.u_theta / p.iyy,
        (p.ixx - p.iyy) / p.izz * dphi * dth + u.u_psi / p.izz,
    );

    QuadState {
        pos: s.vel,
        vel: acc,
        att: s.att_rate,
        att_rate: ang_acc,
    }
}

/// One classic fourth-order Runge–Kutta step of length `dt_s` (s).
///
/// The rotor speeds are clamped to `[0, max_rotor_speed_radps]` and held
/// constant over the step.
pub fn step_rk4(p: &QuadParams, s: &QuadState, rotor_radps: [f64; 4], dt_s: f64) -> QuadState {
    let w = clamp_rotors(p, rotor_radps);
    let k1 = derivative(p, s, w);
    let k2 = derivative(p, &s.add_scaled(&k1, 0.5 * dt_s), w);
    let k3 = derivative(p, &s.add_scaled(&k2, 0.5 * dt_s), w);
    let k4 = derivative(p, &s.add_scaled(&k3, dt_s), w);
    let sum = k1.add_scaled(&k2, 2.0).add_scaled(&k3, 2.0).add_scaled(&k4, 1.0);
    s.add_scaled(&sum, dt_s / 6.0)
}

/// Inverse of (2.22): rotor speeds (rad/s) realising `U_Z, U_φ, U_θ, U_ψ`.
///
/// Solves the linear system in the squared speeds `w_i²`, clamps each
/// square to `[0, max²]` and takes the square root. For inputs that need no
/// clamping, [`inputs_from_rotors`] of the result reproduces the inputs.
pub fn mix(p: &QuadParams, u_z: f64, u_phi: f64, u_theta: f64, u_psi: f64) -> [f64; 4] {
    let b = p.thrust_factor;
    let sum = u_z / b; // s1 + s2 + s3 + s4
    let roll = u_phi / (p.arm_m * b); // s2 - s4
    let pitch = u_theta / (p.arm_m * b); // s3 - s1
    let yaw = u_psi / p.drag_factor; // s1 - s2 + s3 - s4
    let s13 = 0.25 * (sum + yaw);
    let s24 = 0.25 * (sum - yaw);
    let squares = [s13 - 0.5 * pitch, s24 + 0.5 * roll, s13 + 0.5 * pitch, s24 - 0.5 * roll];
    let max_sq = p.max_rotor_speed_radps.max(0.0).powi(2);
    // `max`/`min` (rather than `clamp`) also map NaN to a bound.
    squares.map(|sq| sq.max(0.0).min(max_sq).sqrt())
}

/// Gains of one PID channel.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PidGains {
    /// Proportional gain.
    pub kp: f64,
    /// Integral gain.
    pub ki: f64,
    /// Derivative gain (acts on the measured rate, see [`QuadController`]).
    pub kd: f64,
}

/// Gains of the cascaded controller.
///
/// Position gains map errors in m, m·s, m/s to an acceleration in m/s².
/// Attitude gains map errors in rad, rad·s, rad/s to an angular
/// acceleration in rad/s²; the controller multiplies by the inertia to get
/// the torque of (2.26), i.e. the thesis gain is `I · k` (a
/// reparametrisation that makes the gains vehicle-independent).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct QuadGains {
    /// Outer loop (2.28), X and Y axes.
    pub position_xy: PidGains,
    /// Outer loop (2.28), Z axis.
    pub position_z: PidGains,
    /// Inner loop (2.26), roll and pitch.
    pub attitude_rp: PidGains,
    /// Inner loop (2.26), yaw.
    pub attitude_yaw: PidGains,
    /// Limit on |φ_d| and |θ_d| (rad): the small-angle range of (2.23).
    pub max_tilt_rad: f64,
    /// Anti-windup: bound on the integral contribution `Ki ∫e` of each
    /// position axis (m/s²).
    pub max_position_integral_mps2: f64,
    /// Anti-windup (integral separation): a position axis integrates its
    /// error only while `|e| <=` this (m). Without it the error area
    /// accumulated during a large set-point change is released only on the
    /// slow integral pole (≈ `ki/kp` rad/s) and shows up as a long
    /// overshoot tail.
    pub position_integral_zone_m: f64,
    /// Companion of [`QuadGains::position_integral_zone_m`]: an axis also
    /// integrates while its velocity error `|v_ref − v| <=` this (m/s),
    /// i.e. when the loop is quasi-steady. This keeps the integrator
    /// working against a constant disturbance (e.g. a mass error) whose
    /// proportional-only offset exceeds the position zone.
    pub position_integral_zone_mps: f64,
    /// Anti-windup: bound on the integral contribution `Ki ∫e` of each
    /// attitude axis (rad/s²).
    pub max_attitude_integral_radps2: f64,
    /// Lower bound on the commanded vertical specific force `μz + g`, as a
    /// fraction of `g`, so the inversion (2.30) never commands free fall or
    /// inverted flight.
    pub min_vertical_accel_frac: f64,
}

impl Default for QuadGains {
    /// Tuned for a 50 Hz controller with zero-order hold on rotor speeds
    /// (see the closed-loop tests). Inner roll/pitch loop: `ω ≈ 14 rad/s`,
    /// `ζ ≈ 1` (`kp = ω²`, `kd = 2ζω`), well below the 50 Hz Nyquist rate
    /// so the 20 ms zero-order hold costs little phase; yaw: `ω = 5 rad/s`.
    /// Outer loop: `ω = 2 rad/s`, `ζ = 0.9`, about 7× slower than the
    /// inner loop. Integral gains are sized for removing model errors
    /// (integral separation keeps them out of set-point transients).
    fn default() -> Self {
        Self {
            position_xy: PidGains {
                kp: 4.0,
                ki: 0.8,
                kd: 3.6,
            },
            position_z: PidGains {
                kp: 4.0,
                ki: 1.0,
                kd: 3.6,
            },
            attitude_rp: PidGains {
                kp: 200.0,
                ki: 5.0,
                kd: 28.0,
            },
            attitude_yaw: PidGains {
                kp: 25.0,
                ki: 0.5,
                kd: 10.0,
            },
            max_tilt_rad: 0.35,
            max_position_integral_mps2: 3.0,
            position_integral_zone_m: 0.1,
            position_integral_zone_mps: 0.05,
            max_attitude_integral_radps2: 5.0,
            min_vertical_accel_frac: 0.2,
        }
    }
}

/// Reference for the position controller (world frame).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct QuadReference {
    /// Desired position (m).
    pub pos: Vector3<f64>,
    /// Desired velocity (m/s) (derivative feedforward; zero for set-points).
    pub vel: Vector3<f64>,
    /// Desired acceleration (m/s²) (feedforward; zero for set-points).
    pub acc: Vector3<f64>,
    /// Desired yaw ψ_d (rad), treated as constant by the inversion (2.30).
    pub yaw_rad: f64,
}

/// Cascaded PID controller: position (2.28) → inversion (2.30) →
/// attitude (2.26) → mixer (inverse of (2.22)).
///
/// * Derivative terms act on measured rates, not on a differentiated error:
///   the position loop uses `ė = v_ref − v` and the attitude loop uses
///   `ė = −(measured Euler rate)` (desired angles are treated as constant
///   over a control period), so reference steps cause no derivative kick.
/// * Addition to (2.28): the reference acceleration is fed forward,
///   `μ = a_ref + Kp e + Ki ∫e + Kd ė`.
/// * The horizontal part of μ is limited so that the resulting tilt stays
///   within `max_tilt_rad`, and φ_d, θ_d are clamped to it as well.
/// * The inversion uses ψ_d as (2.30) prescribes, i.e. it assumes ψ = ψ_d.
///   While yaw is still converging the horizontal force is rotated by
///   ψ − ψ_d, which shows up as a cross-axis excursion (≈ 0.12 m during a
///   1 m step combined with a 0.7 rad yaw change, ≈ 0.03 m if the measured
///   ψ were used instead).
/// * Yaw torque has the lowest priority in the mixer (the OS4 drag factor
///   gives little yaw authority); see `limit_yaw_torque`.
/// * Integrators are clamped (anti-windup); the horizontal position
///   integrators additionally stop integrating while the tilt limit is
///   active, and each axis integrates only inside
///   [`QuadGains::position_integral_zone_m`] or while quasi-steady
///   ([`QuadGains::position_integral_zone_mps`]) (integral separation).
#[derive(Debug, Clone, Default)]
pub struct QuadController {
    gains: QuadGains,
    pos_integral: Vector3<f64>,
    att_integral: Vector3<f64>,
    horizontal_saturated: bool,
    /// The attitude the last step asked for (φ_d, θ_d, ψ_d), for plots.
    desired_att: Vector3<f64>,
}

/// Wraps an angle to `(-π, π]`.
fn wrap_angle(a: f64) -> f64 {
    let two_pi = std::f64::consts::TAU;
    let mut r = a.rem_euclid(two_pi);
    if r > std::f64::consts::PI {
        r -= two_pi;
    }
    r
}

/// Limits the yaw torque so that, if possible, the mixer needs no clamping
/// for the given thrust and roll/pitch torques.
///
/// The rotor drag factor is small (`d/b ≈ 0.024 m` for OS4), so a yaw error
/// quickly asks for more differential rotor speed than exists; unlimited,
/// the clamping in [`mix`] would then cut thrust and roll/pitch authority.
/// Yaw is therefore given the lowest priority: with `s_i = w_i²`,
/// `A = U_Z/b`, `B = U_φ/(Lb)`, `C = U_θ/(Lb)`, `D = U_ψ/d`, all four
/// `s_i ∈ [0, M]` iff `D ∈ [max(2|C| − A, A + 2|B| − 4M),
/// min(A − 2|B|, 4M − A − 2|C|)]`. If that interval is empty, no yaw
/// torque is commanded.
fn limit_yaw_torque(p: &QuadParams, u_z: f64, u_phi: f64, u_theta: f64, u_psi: f64) -> f64 {
    let b = p.thrust_factor;
    let a = u_z / b;
    let roll = (u_phi / (p.arm_m * b)).abs();
    let pitch = (u_theta / (p.arm_m * b)).abs();
    let m4 = 4.0 * p.max_rotor_speed_radps.powi(2);
    let lo = (2.0 * pitch - a).max(a + 2.0 * roll - m4);
    let hi = (a - 2.0 * roll).min(m4 - a - 2.0 * pitch);
    let d = u_psi / p.drag_factor;
    if lo <= hi {
        d.clamp(lo, hi) * p.drag_factor
    } else {
        0.0
    }
}

/// Clamps an integrator state so that `|ki · state| <= limit`.
fn clamp_integral(state: f64, ki: f64, limit: f64) -> f64 {
    if ki.abs() > 0.0 && limit.is_finite() {
        let bound = (limit / ki.abs()).abs();
        state.clamp(-bound, bound)
    } else if ki == 0.0 {
        0.0
    } else {
        state
    }
}

impl QuadController {
    /// A controller with zeroed integrators.
    pub fn new(gains: QuadGains) -> Self {
        Self {
            gains,
            ..Self::default()
        }
    }

    /// The gains in use.
    pub fn gains(&self) -> &QuadGains {
        &self.gains
    }

    /// The attitude (φ_d, θ_d, ψ_d) (rad) the last step asked of the inner loop.
    pub fn desired_attitude(&self) -> Vector3<f64> {
        self.desired_att
    }

    /// Zeroes the integrators.
    pub fn reset(&mut self) {
        self.pos_integral = Vector3::zeros();
        self.att_integral = Vector3::zeros();
        self.horizontal_saturated = false;
    }

    /// One control step: cascaded position PID (2.28) -> inversion (2.30)
    /// -> attitude PID (2.26) -> mix (2.22). `dt_s` is the control period
    /// (the rotor speeds it returns are held for `dt_s` by the caller, who
    /// integrates physics with a finer step). A non-finite or non-positive
    /// `dt_s` leaves the integrators unchanged.
    pub fn step(&mut self, p: &QuadParams, s: &QuadState, r: &QuadReference, dt_s: f64) -> [f64; 4] {
        let g = self.gains;
        let dt = if dt_s.is_finite() && dt_s > 0.0 { dt_s } else { 0.0 };
        let grav = p.gravity_mps2;

        // ---- Outer loop (2.28) + feedforward.
        let e = r.pos - s.pos;
        let e_dot = r.vel - s.vel;
        let axis_gains = [g.position_xy, g.position_xy, g.position_z];
        for (i, pg) in axis_gains.iter().enumerate() {
            let integrate = (i == 2 || !self.horizontal_saturated)
                && (e[i].abs() <= g.position_integral_zone_m || e_dot[i].abs() <= g.position_integral_zone_mps);
            if integrate {
                self.pos_integral[i] += e[i] * dt;
            }
            self.pos_integral[i] = clamp_integral(self.pos_integral[i], pg.ki, g.max_position_integral_mps2);
        }
        let mut mu = Vector3::zeros();
        for (i, pg) in axis_gains.iter().enumerate() {
            mu[i] = r.acc[i] + pg.kp * e[i] + pg.ki * self.pos_integral[i] + pg.kd * e_dot[i];
        }

        // Keep thrust pointing up and within what the rotors can deliver.
        let max_acc = p.max_thrust_n() / p.mass_kg;
        let vert = (mu.z + grav).clamp(g.min_vertical_accel_frac.max(0.0) * grav, max_acc);
        // Tilt limit: |μ_xy| <= (μz + g) tan(max_tilt) keeps both desired
        // angles of (2.30) within max_tilt.
        let max_tilt = g.max_tilt_rad.abs();
        let max_h = vert * max_tilt.tan();
        let h_norm = (mu.x * mu.x + mu.y * mu.y).sqrt();
        self.horizontal_saturated = h_norm > max_h;
        if self.horizontal_saturated && h_norm > 0.0 {
            let k = max_h / h_norm;
            mu.x *= k;
            mu.y *= k;
        }

        // ---- Inversion (2.30), constant ψ_d.
        let psi_d = r.yaw_rad;
        let (spsi, cpsi) = psi_d.sin_cos();
        let u_z = (p.mass_kg * (mu.x * mu.x + mu.y * mu.y + vert * vert).sqrt()).min(p.max_thrust_n());
        let phi_arg = if u_z > 0.0 {
            (p.mass_kg * (mu.x * spsi - mu.y * cpsi) / u_z).clamp(-1.0, 1.0)
        } else {
            0.0
        };
        let phi_d = phi_arg.asin().clamp(-max_tilt, max_tilt);
        let theta_d = ((mu.x * cpsi + mu.y * spsi) / vert).atan().clamp(-max_tilt, max_tilt);

        // ---- Inner loop (2.26), derivative on measured rate.
        self.desired_att = Vector3::new(phi_d, theta_d, psi_d);
        let att_err = Vector3::new(
            wrap_angle(phi_d - s.att.x),
            wrap_angle(theta_d - s.att.y),
            wrap_angle(psi_d - s.att.z),
        );
        let att_gains = [g.attitude_rp, g.attitude_rp, g.attitude_yaw];
        let inertia = [p.ixx, p.iyy, p.izz];
        let mut torque = [0.0; 3];
        for (i, ag) in att_gains.iter().enumerate() {
            self.att_integral[i] = clamp_integral(
                self.att_integral[i] + att_err[i] * dt,
                ag.ki,
                g.max_attitude_integral_radps2,
            );
            let ang_acc = ag.kp * att_err[i] + ag.ki * self.att_integral[i] - ag.kd * s.att_rate[i];
            torque[i] = inertia[i] * ang_acc;
        }

        // ---- Mixer, inverse of (2.22), yaw with lowest priority.
        let u_psi = limit_yaw_torque(p, u_z, torque[0], torque[1], torque[2]);
        mix(p, u_z, torque[0], torque[1], u_psi)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const CTRL_DT: f64 = 0.02;
    const PHYS_DT: f64 = 0.001;
    const SUBSTEPS: usize = 20;

    struct Trace {
        t: Vec<f64>,
        states: Vec<QuadState>,
        refs: Vec<QuadReference>,
        max_tilt: f64,
    }

    /// Controller at 50 Hz with ZOH on rotor speeds, physics RK4 at 1 ms.
    fn simulate(s0: QuadState, duration_s: f64, reference: impl Fn(f64) -> QuadReference) -> Trace {
        let p = QuadParams::default();
        simulate_with(&p, &p, s0, duration_s, reference)
    }

    /// As [`simulate`], with separate plant and controller-model params.
    fn simulate_with(
        plant: &QuadParams,
        p: &QuadParams,
        s0: QuadState,
        duration_s: f64,
        reference: impl Fn(f64) -> QuadReference,
    ) -> Trace {
        let mut c = QuadController::new(QuadGains::default());
        let mut s = s0;
        let n = (duration_s / CTRL_DT).round() as usize;
        let mut tr = Trace {
            t: Vec::with_capacity(n),
            states: Vec::with_capacity(n),
            refs: Vec::with_capacity(n),
            max_tilt: 0.0,
        };
        for k in 0..n {
            let t = k as f64 * CTRL_DT;
            let r = reference(t);
            let w = c.step(p, &s, &r, CTRL_DT);
            for _ in 0..SUBSTEPS {
                s = step_rk4(plant, &s, w, PHYS_DT);
                tr.max_tilt = tr.max_tilt.max(s.att.x.abs()).max(s.att.y.abs());
            }
            assert!(s.pos.iter().all(|v| v.is_finite()), "state blew up");
            tr.t.push(t + CTRL_DT);
            tr.states.push(s);
            tr.refs.push(r);
        }
        tr
    }

    fn hover_state(h: f64) -> QuadState {
        QuadState {
            pos: Vector3::new(0.0, 0.0, h),
            ..QuadState::default()
        }
    }

    #[test]
    fn default_params_are_valid() {
        let p = QuadParams::default();
        assert_eq!(p.validate(), Ok(()));
        let bad = QuadParams {
            max_rotor_speed_radps: 100.0,
            ..p
        };
        assert!(matches!(bad.validate(), Err(QuadParamsError::CannotHover { .. })));
        let bad = QuadParams { mass_kg: -1.0, ..p };
        assert!(matches!(
            bad.validate(),
            Err(QuadParamsError::NotPositive { name: "mass_kg", .. })
        ));
    }

    #[test]
    fn hover_balances_gravity_and_stays_put() {
        let p = QuadParams::default();
        let wh = p.hover_rotor_speed();
        assert!(wh > 200.0 && wh < p.max_rotor_speed_radps);
        let u = inputs_from_rotors(&p, [wh; 4]);
        let mg = p.mass_kg * p.gravity_mps2;
        assert!(((u.u_z - mg) / mg).abs() < 1e-9, "U_Z = {}", u.u_z);
        assert_eq!(u.u_phi, 0.0);
        assert_eq!(u.u_theta, 0.0);
        assert_eq!(u.u_psi, 0.0);
        assert_eq!(u.omega_r, 0.0);

        let s0 = hover_state(2.0);
        let mut s = s0;
        for _ in 0..10_000 {
            s = step_rk4(&p, &s, [wh; 4], PHYS_DT);
        }
        let drift = (s.pos - s0.pos).norm();
        assert!(drift < 1e-6, "drift {drift}");
        assert!(s.att.norm() < 1e-12 && s.att_rate.norm() < 1e-12);
    }

    #[test]
    fn rk4_clamps_rotor_speeds() {
        let p = QuadParams::default();
        let s0 = hover_state(0.0);
        let a = step_rk4(&p, &s0, [1e6; 4], 0.01);
        let b = step_rk4(&p, &s0, [p.max_rotor_speed_radps; 4], 0.01);
        assert_eq!(a, b);
        let c = step_rk4(&p, &s0, [-50.0; 4], 0.01);
        let d = step_rk4(&p, &s0, [0.0; 4], 0.01);
        assert_eq!(c, d);
    }

    #[test]
    fn derivative_signs_match_2_20() {
        let p = QuadParams::default();
        let wh = p.hover_rotor_speed();
        // Positive pitch accelerates +X, positive roll accelerates -Y (ψ = 0).
        let s = QuadState {
            att: Vector3::new(0.0, 0.1, 0.0),
            ..QuadState::default()
        };
        assert!(derivative(&p, &s, [wh; 4]).vel.x > 0.0);
        let s = QuadState {
            att: Vector3::new(0.1, 0.0, 0.0),
            ..QuadState::default()
        };
        assert!(derivative(&p, &s, [wh; 4]).vel.y < 0.0);
        // w3 > w1 gives positive pitch acceleration, w2 > w4 positive roll.
        let d = derivative(&p, &QuadState::default(), [wh - 10.0, wh, wh + 10.0, wh]);
        assert!(d.att_rate.y > 0.0 && d.att_rate.x.abs() < 1e-12);
        let d = derivative(&p, &QuadState::default(), [wh, wh + 10.0, wh, wh - 10.0]);
        assert!(d.att_rate.x > 0.0 && d.att_rate.y.abs() < 1e-12);
        // Gyroscopic coupling: with Ω != 0, a pitch rate induces roll accel.
        let s = QuadState {
            att_rate: Vector3::new(0.0, 1.0, 0.0),
            ..QuadState::default()
        };
        let w = [wh, wh + 5.0, wh, wh + 5.0]; // Ω = 10, U_φ = U_θ = 0
        let d = derivative(&p, &s, w);
        let expected = -p.rotor_inertia / p.ixx * 1.0 * 10.0;
        assert!((d.att_rate.x - expected).abs() < 1e-12);
    }

    #[test]
    fn mix_inverts_2_22() {
        let p = QuadParams::default();
        let wh = p.hover_rotor_speed();
        let cases = [
            [wh, wh, wh, wh],
            [200.0, 250.0, 300.0, 220.0],
            [410.0, 120.0, 330.0, 90.0],
            [0.0, 10.0, 449.0, 300.0],
        ];
        for w in cases {
            let u = inputs_from_rotors(&p, w);
            let back = mix(&p, u.u_z, u.u_phi, u.u_theta, u.u_psi);
            for i in 0..4 {
                assert!((back[i] - w[i]).abs() < 1e-6, "{w:?} -> {back:?}");
            }
        }
        // Round trip the other way, inputs -> speeds -> inputs.
        let (uz, uphi, uth, upsi) = (7.0, 0.05, -0.08, 0.01);
        let w = mix(&p, uz, uphi, uth, upsi);
        let u = inputs_from_rotors(&p, w);
        assert!((u.u_z - uz).abs() < 1e-9);
        assert!((u.u_phi - uphi).abs() < 1e-9);
        assert!((u.u_theta - uth).abs() < 1e-9);
        assert!((u.u_psi - upsi).abs() < 1e-9);
        // Out of range: clamped to [0, max].
        let w = mix(&p, 100.0, 0.0, 0.0, 0.0);
        assert!(w.iter().all(|&x| x == p.max_rotor_speed_radps));
        let w = mix(&p, -1.0, 0.0, 0.0, 0.0);
        assert!(w.iter().all(|&x| x == 0.0));
        let w = mix(&p, f64::NAN, 0.0, 0.0, 0.0);
        assert!(w.iter().all(|x| x.is_finite()));
    }

    /// Settling time (2% band, staying there to the end) and overshoot.
    fn step_metrics(tr: &Trace, axis: usize, target: f64, start: f64) -> (f64, f64) {
        let amp = (target - start).abs();
        let mut settle = 0.0;
        for (k, s) in tr.states.iter().enumerate() {
            if (s.pos[axis] - target).abs() > 0.02 * amp {
                settle = tr.t[k];
            }
        }
        let dir = (target - start).signum();
        let peak = tr
            .states
            .iter()
            .map(|s| (s.pos[axis] - target) * dir)
            .fold(f64::NEG_INFINITY, f64::max);
        (settle, 100.0 * peak.max(0.0) / amp)
    }

    fn check_step(axis: usize, yaw: f64, max_settle_s: f64, cross_tol_m: f64) {
        let h = 2.0;
        let s0 = hover_state(h);
        let mut target = Vector3::new(0.0, 0.0, h);
        target[axis] += 1.0;
        let tr = simulate(s0, 12.0, |_| QuadReference {
            pos: target,
            yaw_rad: yaw,
            ..QuadReference::default()
        });
        let (settle, overshoot) = step_metrics(&tr, axis, target[axis], s0.pos[axis]);
        let max_tilt = QuadGains::default().max_tilt_rad;
        println!(
            "step axis {axis} yaw {yaw}: settling(2%) = {settle:.2} s, overshoot = {overshoot:.2} %, max tilt = {:.4} rad",
            tr.max_tilt
        );
        assert!(settle <= max_settle_s, "settling {settle} s");
        assert!(tr.max_tilt <= max_tilt + 0.02, "tilt {}", tr.max_tilt);
        // The other axes stay close.
        let worst_cross = tr
            .states
            .iter()
            .flat_map(|s| (0..3).filter(|&j| j != axis).map(move |j| (s.pos[j] - target[j]).abs()))
            .fold(0.0, f64::max);
        println!("  worst cross-axis excursion {worst_cross:.4} m");
        for s in &tr.states {
            for j in 0..3 {
                if j != axis {
                    let cross = (s.pos[j] - target[j]).abs();
                    assert!(cross < cross_tol_m, "cross axis {j}: {cross}");
                }
            }
        }
        let last = tr.states.last().map(|s| s.pos).unwrap_or_default();
        assert!((last - target).norm() < 0.01);
        assert!(tr.refs.iter().all(|r| r.pos == target));
    }

    #[test]
    fn step_x_settles() {
        check_step(0, 0.0, 3.0, 0.03);
    }

    #[test]
    fn step_y_settles() {
        check_step(1, 0.0, 3.0, 0.03);
    }

    #[test]
    fn step_z_settles() {
        check_step(2, 0.0, 3.0, 0.03);
    }

    #[test]
    fn step_x_with_yaw_settles() {
        // Yaw target away from the initial heading: the inversion must
        // use ψ_d, and yaw converges alongside.
        check_step(0, 0.7, 4.0, 0.2);
    }

    #[test]
    fn integrator_removes_model_error() {
        // Plant 15% heavier and with 10% weaker rotors than the model the
        // controller uses: the position integrator must remove the offset.
        let model = QuadParams::default();
        let plant = QuadParams {
            mass_kg: model.mass_kg * 1.15,
            thrust_factor: model.thrust_factor * 0.9,
            ixx: model.ixx * 1.2,
            iyy: model.iyy * 1.2,
            ..model
        };
        let target = Vector3::new(1.0, -1.0, 3.0);
        let tr = simulate_with(&plant, &model, hover_state(2.0), 40.0, |_| QuadReference {
            pos: target,
            ..QuadReference::default()
        });
        let mut settle = 0.0;
        for (k, s) in tr.states.iter().enumerate() {
            if (s.pos - target).norm() > 0.02 {
                settle = tr.t[k];
            }
        }
        println!(
            "model error: settles within 2 cm after {settle:.2} s, max tilt {:.4}",
            tr.max_tilt
        );
        assert!(settle < 30.0, "settling {settle}");
        assert!(tr.max_tilt <= QuadGains::default().max_tilt_rad + 0.03);
    }

    #[test]
    fn large_diagonal_step_is_stable() {
        let target = Vector3::new(6.0, -4.0, 5.0);
        let tr = simulate(hover_state(1.0), 20.0, |_| QuadReference {
            pos: target,
            yaw_rad: 0.0,
            ..QuadReference::default()
        });
        let mut settle = 0.0;
        for (k, s) in tr.states.iter().enumerate() {
            if (s.pos - target).norm() > 0.05 {
                settle = tr.t[k];
            }
        }
        println!(
            "large step: within 5 cm after {settle:.2} s, max tilt {:.4}",
            tr.max_tilt
        );
        assert!(settle < 10.0);
        assert!(tr.max_tilt <= QuadGains::default().max_tilt_rad + 0.02);
    }

    #[test]
    fn tracks_constant_velocity_ramp() {
        let v = Vector3::new(0.5, 0.3, 0.1);
        let p0 = Vector3::new(0.0, 0.0, 2.0);
        let tr = simulate(hover_state(2.0), 20.0, |t| QuadReference {
            pos: p0 + v * t,
            vel: v,
            ..QuadReference::default()
        });
        let mut worst: f64 = 0.0;
        for (k, s) in tr.states.iter().enumerate() {
            if tr.t[k] > 5.0 {
                let rp = p0 + v * tr.t[k];
                worst = worst.max((s.pos - rp).norm());
            }
        }
        println!("ramp: worst error after 5 s = {worst:.4} m");
        assert!(worst < 0.1, "ramp error {worst}");
    }

    #[test]
    fn tracks_slow_circle_with_feedforward() {
        let (rad, w) = (2.0, 0.4); // 0.8 m/s, 0.32 m/s² centripetal
        let c = Vector3::new(0.0, 0.0, 3.0);
        let at = |t: f64| {
            let (s, co) = (w * t).sin_cos();
            QuadReference {
                pos: c + Vector3::new(rad * co, rad * s, 0.0),
                vel: Vector3::new(-rad * w * s, rad * w * co, 0.0),
                acc: Vector3::new(-rad * w * w * co, -rad * w * w * s, 0.0),
                yaw_rad: 0.0,
            }
        };
        let s0 = QuadState {
            pos: at(0.0).pos,
            ..QuadState::default()
        };
        let tr = simulate(s0, 30.0, at);
        let mut worst: f64 = 0.0;
        for (k, s) in tr.states.iter().enumerate() {
            if tr.t[k] > 5.0 {
                worst = worst.max((s.pos - at(tr.t[k]).pos).norm());
            }
        }
        println!("circle: worst error after 5 s = {worst:.4} m");
        assert!(worst < 0.1, "circle error {worst}");
    }

    #[test]
    fn controller_is_deterministic_and_resettable() {
        let p = QuadParams::default();
        let s = hover_state(1.0);
        let r = QuadReference {
            pos: Vector3::new(1.0, -1.0, 2.0),
            ..QuadReference::default()
        };
        let mut a = QuadController::new(QuadGains::default());
        let mut b = QuadController::new(QuadGains::default());
        for _ in 0..10 {
            assert_eq!(a.step(&p, &s, &r, CTRL_DT), b.step(&p, &s, &r, CTRL_DT));
        }
        a.reset();
        let mut fresh = QuadController::new(QuadGains::default());
        assert_eq!(a.step(&p, &s, &r, CTRL_DT), fresh.step(&p, &s, &r, CTRL_DT));
        // Garbage dt does not poison the integrators.
        let w = a.step(&p, &s, &r, f64::NAN);
        assert!(w.iter().all(|x| x.is_finite()));
    }
}
