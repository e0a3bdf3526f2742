//! The nudge filter of the paper §IV-C (design brief §5): turns device poses into the
//! correction offset `b` applied to every commanded action, `a_corr = a_base ⊕ b`.
//!
//! While the button is held, at each 15 Hz tick:
//!
//! - `Δp_t = [t_t − t_ref ; EulerXYZ(R_t R_refᵀ)]` against the device pose cached at the press;
//! - the target is `γ Δp_t` (translation scaled by γ, Euler angles scaled by γ) with the
//!   device's gripper override;
//! - `b̃_t = b_{t−1} ⊕ α (target ⊖ b_{t−1})`, `α = dt / (τ + dt)`, the difference taken in the
//!   Lie-algebra coordinates `[Δt; rotation vector]` of [`Offset`];
//! - `b_t = b_{t−1} ⊕ clip(b̃_t ⊖ b_{t−1}, r_max dt)`, translation and rotation limited apart;
//! - `b_t` is bounded: `|Δt| ≤ max_translation`, `angle(ΔR) ≤ max_rotation`.
//!
//! After release (or when the device falls silent) the offset decays to the identity,
//! exponentially in the Lie algebra with time constant `decay_tau`, under the same slew
//! limit; the gripper override ends with the release.
//!
//! The offset applied at a 125 Hz cycle moves linearly (slerp in rotation) from the previous
//! tick's `b` to the current one across the tick period, so the command has no 15 Hz
//! staircase (the cost is one tick, 67 ms, of delay); its gripper override is the current
//! tick's.

use nalgebra::{Vector3, Vector6};
use shm_types::Offset;
use shm_types::interpolation::slerp;
use shm_types::pose::{euler_xyz, from_euler_xyz, rotation_from_vector, rotation_to_vector};

use crate::nudge_packet::NudgeSample;

/// Filter parameters.
#[derive(Clone, Copy, Debug, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct NudgeFilterConfig {
    /// Tick rate, Hz (15 in the paper).
    pub rate_hz: f64,
    /// Scale γ from device motion to offset.
    pub gamma: f64,
    /// Low-pass time constant τ, s.
    pub tau_s: f64,
    /// Slew limit of the translation, m/s.
    pub max_translation_rate: f64,
    /// Slew limit of the rotation, rad/s.
    pub max_rotation_rate: f64,
    /// Time constant of the decay after release, s.
    pub decay_tau_s: f64,
    /// Hard bound on the offset's translation, m.
    pub max_translation: f64,
    /// Hard bound on the offset's rotation angle, rad.
    pub max_rotation: f64,
    /// A sample older than this counts as a released button, s.
    pub stale_after_s: f64,
    /// Below this translation (m) and angle (rad) a decaying offset snaps to the identity.
    pub identity_epsilon: f64,
}

impl Default for NudgeFilterConfig {
    fn default() -> Self {
        Self {
            rate_hz: 15.0,
            gamma: 1.0,
            tau_s: 0.2,
            max_translation_rate: 0.10,
            max_rotation_rate: 0.5,
            decay_tau_s: 0.5,
            max_translation: 0.10,
            max_rotation: 0.5,
            stale_after_s: 0.25,
            identity_epsilon: 1e-5,
        }
    }
}

impl NudgeFilterConfig {
    /// Checks that every parameter is finite and in range.
    pub fn validate(&self) -> Result<(), String> {
        let positive = [
            ("rate_hz", self.rate_hz),
            ("gamma", self.gamma),
            ("max_translation_rate", self.max_translation_rate),
            ("max_rotation_rate", self.max_rotation_rate),
            ("decay_tau_s", self.decay_tau_s),
            ("max_translation", self.max_translation),
            ("max_rotation", self.max_rotation),
            ("stale_after_s", self.stale_after_s),
            ("identity_epsilon", self.identity_epsilon),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("nudge.{name} must be finite and > 0, got {v}"));
            }
        }
        if !(self.tau_s.is_finite() && self.tau_s >= 0.0) {
            return Err(format!(
                "nudge.tau_s must be finite and >= 0, got {}",
                self.tau_s
            ));
        }
        if self.max_rotation >= std::f64::consts::PI {
            return Err("nudge.max_rotation must be below π".into());
        }
        // The filter ticks inside the 125 Hz loop: faster ticks never run, and a tick period
        // of hours (a tiny rate) would overflow the nanosecond clock arithmetic.
        if !(1.0..=125.0).contains(&self.rate_hz) {
            return Err(format!(
                "nudge.rate_hz must be in [1, 125] (the loop's rate), got {}",
                self.rate_hz
            ));
        }
        for (name, v) in [
            ("tau_s", self.tau_s),
            ("decay_tau_s", self.decay_tau_s),
            ("stale_after_s", self.stale_after_s),
        ] {
            if v > 3600.0 {
                return Err(format!("nudge.{name} must be at most 3600 s, got {v}"));
            }
        }
        Ok(())
    }

    /// Tick period dt, s.
    pub fn dt(&self) -> f64 {
        1.0 / self.rate_hz
    }

    /// Low-pass gain α = dt / (τ + dt).
    pub fn alpha(&self) -> f64 {
        self.dt() / (self.tau_s + self.dt())
    }
}

/// The filter state.
#[derive(Clone, Debug)]
pub struct NudgeFilter {
    config: NudgeFilterConfig,
    period_ns: u64,
    next_tick_ns: Option<u64>,
    reference: Option<(Vector3<f64>, nalgebra::UnitQuaternion<f64>)>,
    offset: Offset,
    previous: Offset,
    last_tick_ns: u64,
    applied: Offset,
    /// Ticks run since start.
    pub ticks: u64,
    /// Ticks whose step was cut by the slew limit.
    pub slew_limited: u64,
    /// Ticks whose offset was cut by the hard bound.
    pub bound_limited: u64,
    /// Ticks whose step was not finite and was dropped.
    pub rejected_steps: u64,
}

/// Caps a 3-vector's norm at `limit`; returns whether it was cut. A vector that is not finite
/// (an infinite displacement: ∞ · 0 would be NaN) becomes zero, and counts as cut.
fn cap(v: &mut Vector3<f64>, limit: f64) -> bool {
    let n = v.norm();
    if !n.is_finite() {
        *v = Vector3::zeros();
        true
    } else if n > limit {
        *v *= limit / n;
        true
    } else {
        false
    }
}

impl NudgeFilter {
    /// A filter at the identity offset. The config must be valid ([`NudgeFilterConfig::validate`]).
    pub fn new(config: NudgeFilterConfig) -> Self {
        let period_ns = (1e9 / config.rate_hz).round().max(1.0) as u64;
        Self {
            config,
            period_ns,
            next_tick_ns: None,
            reference: None,
            offset: Offset::identity(),
            previous: Offset::identity(),
            last_tick_ns: 0,
            applied: Offset::identity(),
            ticks: 0,
            slew_limited: 0,
            bound_limited: 0,
            rejected_steps: 0,
        }
    }

    /// The parameters.
    pub fn config(&self) -> &NudgeFilterConfig {
        &self.config
    }

    /// The offset `b` of the last tick.
    pub fn offset(&self) -> &Offset {
        &self.offset
    }

    /// The offset applied at the last [`Self::update`] (interpolated between ticks).
    pub fn applied(&self) -> &Offset {
        &self.applied
    }

    /// Whether the button is held (a reference pose is cached).
    pub fn is_active(&self) -> bool {
        self.reference.is_some()
    }

    /// Whether the applied offset is a correction (the recorded mask).
    pub fn mask(&self) -> bool {
        let eps = self.config.identity_epsilon;
        !self.offset.is_identity(eps) || !self.applied.is_identity(eps)
    }

    /// Called every control cycle with the newest device sample; runs the ticks that are due
    /// and returns the offset to apply this cycle.
    pub fn update(&mut self, now_ns: u64, sample: Option<&NudgeSample>) -> &Offset {
        let stale_ns = (self.config.stale_after_s * 1e9) as u64;
        let live = sample.filter(|s| now_ns.saturating_sub(s.received_ns) <= stale_ns);
        // The reference is cached at the press itself, not at the next tick.
        self.observe_button(live);
        let next = *self.next_tick_ns.get_or_insert(now_ns);
        if now_ns >= next {
            self.previous = self.offset;
            self.last_tick_ns = now_ns;
            self.tick(live);
            // One tick per due period; after a long gap restart the grid instead of bursting.
            let after = next + self.period_ns;
            self.next_tick_ns = Some(if after <= now_ns {
                now_ns + self.period_ns
            } else {
                after
            });
        }
        let f = (now_ns.saturating_sub(self.last_tick_ns) as f64 / self.period_ns as f64).min(1.0);
        self.applied = Offset {
            translation: self.previous.translation
                + (self.offset.translation - self.previous.translation) * f,
            rotation: slerp(&self.previous.rotation, &self.offset.rotation, f),
            gripper: self.offset.gripper,
        };
        &self.applied
    }

    /// Caches the device pose on a press and forgets it on a release.
    fn observe_button(&mut self, sample: Option<&NudgeSample>) {
        match sample.filter(|s| s.button) {
            Some(s) if self.reference.is_none() => self.reference = Some((s.position, s.rotation)),
            Some(_) => {}
            None => self.reference = None,
        }
    }

    /// One filter tick of length dt with the device sample (None: no live device).
    pub fn tick(&mut self, sample: Option<&NudgeSample>) {
        self.ticks += 1;
        self.observe_button(sample);
        let held = sample.filter(|s| s.button);
        let (target, gripper) = match held {
            Some(s) => {
                let (t_ref, r_ref) = *self.reference.get_or_insert((s.position, s.rotation));
                let dt_dev = s.position - t_ref;
                let euler = euler_xyz(&(s.rotation * r_ref.inverse()));
                let g = self.config.gamma;
                let r = rotation_to_vector(&from_euler_xyz(&(euler * g)));
                (
                    Vector6::new(g * dt_dev.x, g * dt_dev.y, g * dt_dev.z, r.x, r.y, r.z),
                    s.gripper,
                )
            }
            None => {
                let k = (-self.config.dt() / self.config.decay_tau_s).exp();
                (self.offset.to_vector() * k, None)
            }
        };
        let alpha = if held.is_some() {
            self.config.alpha()
        } else {
            1.0
        };
        self.step_towards(&target, alpha, gripper);
        if held.is_none() && self.offset.is_identity(self.config.identity_epsilon) {
            self.offset = Offset::identity();
        }
    }

    /// `b ← b ⊕ clip(α (target ⊖ b), r_max dt)`, then the hard bound.
    fn step_towards(&mut self, target: &Vector6<f64>, alpha: f64, gripper: Option<f64>) {
        let b = &self.offset;
        let target_rot = rotation_from_vector(&Vector3::new(target[3], target[4], target[5]));
        let mut dt = (Vector3::new(target[0], target[1], target[2]) - b.translation) * alpha;
        let mut dr = rotation_to_vector(&(target_rot * b.rotation.inverse())) * alpha;
        let dt_s = self.config.dt();
        let cut_t = cap(&mut dt, self.config.max_translation_rate * dt_s);
        let cut_r = cap(&mut dr, self.config.max_rotation_rate * dt_s);
        if cut_t || cut_r {
            self.slew_limited += 1;
        }
        let mut translation = b.translation + dt;
        let rotation = rotation_from_vector(&dr) * b.rotation;
        let mut rv = rotation_to_vector(&rotation);
        let cut_bt = cap(&mut translation, self.config.max_translation);
        let cut_br = cap(&mut rv, self.config.max_rotation);
        if cut_bt || cut_br {
            self.bound_limited += 1;
        }
        let next = Offset {
            translation,
            rotation: rotation_from_vector(&rv),
            gripper: gripper.filter(|g| g.is_finite()),
        };
        // Never a non-finite offset: it would pass every bound (NaN compares false) and
        // freeze the target while the loop reports Running. The step is dropped instead.
        let finite = next.translation.iter().all(|v| v.is_finite())
            && next.rotation.coords.iter().all(|v| v.is_finite());
        if finite {
            self.offset = next;
        } else {
            self.rejected_steps += 1;
        }
    }

    /// Back to the identity, button released.
    pub fn reset(&mut self) {
        self.reference = None;
        self.offset = Offset::identity();
        self.previous = Offset::identity();
        self.applied = Offset::identity();
        self.next_tick_ns = None;
    }
}
