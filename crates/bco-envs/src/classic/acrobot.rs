//! Acrobot-v1 (`gymnasium.envs.classic_control.acrobot.AcrobotEnv`).
//!
//! State `[theta1, theta2, dtheta1, dtheta2]`, observation
//! `[cos θ1, sin θ1, cos θ2, sin θ2, dθ1, dθ2]`. One step is one RK4 step of `dt = 0.2` on the
//! "book" dynamics with the torque as a fifth, constant state component (no torque noise), then
//! `wrap` of the angles into [-π, π] and `bound` of the velocities to ±4π, ±9π. Every expression
//! is evaluated in Gymnasium's order; `x**2` on a float64 calls libm's `pow`, not `x * x`.
//!
//! Gymnasium casts the reset state to float32, so the reset observation applies NumPy's float32
//! `cos`/`sin` (not libm's); a step appends the float64 torque, so everything after is float64.

use std::f64::consts::PI;

use super::numpy::{libm_pow, np_cos_f32, np_sin_f32, uniform};
use super::{discrete_action, reset_needed};
use crate::env::classic_state;
use crate::{Action, Env, EnvError, EnvRng, PhysicalState, Space, Step, seeded_rng};

const ID: &str = "Acrobot-v1";
const LAYOUT: &str = "[theta1, theta2, dtheta1, dtheta2]";

const DT: f64 = 0.2;
const LINK_LENGTH_1: f64 = 1.0;
const LINK_MASS_1: f64 = 1.0;
const LINK_MASS_2: f64 = 1.0;
const LINK_COM_POS_1: f64 = 0.5;
const LINK_COM_POS_2: f64 = 0.5;
const LINK_MOI: f64 = 1.0;
const MAX_VEL_1: f64 = 4.0 * PI;
const MAX_VEL_2: f64 = 9.0 * PI;
const AVAIL_TORQUE: [f64; 3] = [-1.0, 0.0, 1.0];

/// Acrobot-v1: swing the tip of a two-link chain above a line by torquing the middle joint.
pub struct Acrobot {
    state: Option<[f64; 4]>,
    /// Gymnasium's state array is float32 (right after reset). Only the observation depends on
    /// it: a step appends the float64 torque, which makes the integration float64 either way.
    state_is_f32: bool,
    rng: EnvRng,
    observation_space: Space,
    action_space: Space,
}

impl Acrobot {
    pub fn new() -> Self {
        let high = vec![1.0, 1.0, 1.0, 1.0, MAX_VEL_1 as f32, MAX_VEL_2 as f32];
        let low = high.iter().map(|x| -x).collect();
        Self {
            state: None,
            state_is_f32: false,
            rng: seeded_rng(0),
            observation_space: Space::boxed(low, high),
            action_space: Space::Discrete { n: 3 },
        }
    }

    /// `_get_ob()` of a float64 state: libm `cos`/`sin`, then a cast to float32.
    fn obs(s: [f64; 4]) -> Vec<f32> {
        vec![
            s[0].cos() as f32,
            s[0].sin() as f32,
            s[1].cos() as f32,
            s[1].sin() as f32,
            s[2] as f32,
            s[3] as f32,
        ]
    }

    /// `_get_ob()` of a float32 state, as right after Gymnasium's reset: NumPy's float32
    /// `cos`/`sin`.
    fn obs_f32(s: [f32; 4]) -> Vec<f32> {
        vec![
            np_cos_f32(s[0]),
            np_sin_f32(s[0]),
            np_cos_f32(s[1]),
            np_sin_f32(s[1]),
            s[2],
            s[3],
        ]
    }
}

impl Default for Acrobot {
    fn default() -> Self {
        Self::new()
    }
}

/// `_dsdt` with `book_or_nips == "book"`: the derivative of `[θ1, θ2, dθ1, dθ2, torque]`.
fn dsdt(s: [f64; 5]) -> [f64; 5] {
    let (m1, m2, l1) = (LINK_MASS_1, LINK_MASS_2, LINK_LENGTH_1);
    let (lc1, lc2) = (LINK_COM_POS_1, LINK_COM_POS_2);
    let (i1, i2) = (LINK_MOI, LINK_MOI);
    let g = 9.8;
    let a = s[4];
    let [theta1, theta2, dtheta1, dtheta2] = [s[0], s[1], s[2], s[3]];
    // Python-float constants (`lc1**2` etc.) are exact: 0.25, 1.0.
    let d1 =
        m1 * (lc1 * lc1) + m2 * (l1 * l1 + lc2 * lc2 + 2.0 * l1 * lc2 * theta2.cos()) + i1 + i2;
    let d2 = m2 * (lc2 * lc2 + l1 * lc2 * theta2.cos()) + i2;
    let phi2 = m2 * lc2 * g * (theta1 + theta2 - PI / 2.0).cos();
    let phi1 = -m2 * l1 * lc2 * libm_pow(dtheta2, 2.0) * theta2.sin()
        - 2.0 * m2 * l1 * lc2 * dtheta2 * dtheta1 * theta2.sin()
        + (m1 * lc1 + m2 * l1) * g * (theta1 - PI / 2.0).cos()
        + phi2;
    let ddtheta2 =
        (a + d2 / d1 * phi1 - m2 * l1 * lc2 * libm_pow(dtheta1, 2.0) * theta2.sin() - phi2)
            / (m2 * (lc2 * lc2) + i2 - libm_pow(d2, 2.0) / d1);
    let ddtheta1 = -(d2 * ddtheta2 + phi1) / d1;
    [dtheta1, dtheta2, ddtheta1, ddtheta2, 0.0]
}

/// `rk4(derivs, y0, [0, dt])`: one classic Runge–Kutta step, with NumPy's elementwise order.
fn rk4(y0: [f64; 5], dt: f64) -> [f64; 5] {
    let dt2 = dt / 2.0;
    let axpy =
        |y: [f64; 5], h: f64, k: [f64; 5]| -> [f64; 5] { std::array::from_fn(|i| y[i] + h * k[i]) };
    let k1 = dsdt(y0);
    let k2 = dsdt(axpy(y0, dt2, k1));
    let k3 = dsdt(axpy(y0, dt2, k2));
    let k4 = dsdt(axpy(y0, dt, k3));
    // `y0 + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)`
    std::array::from_fn(|i| y0[i] + dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]))
}

/// `wrap(x, m, M)`: shift by `M - m` until `m <= x <= M`.
fn wrap(mut x: f64, m: f64, big_m: f64) -> f64 {
    let diff = big_m - m;
    while x > big_m {
        x -= diff;
    }
    while x < m {
        x += diff;
    }
    x
}

/// `bound(x, m, M)`: `min(max(x, m), M)` with Python's builtins.
fn bound(x: f64, m: f64, big_m: f64) -> f64 {
    let lo = if m > x { m } else { x };
    if big_m < lo { big_m } else { lo }
}

impl Env for Acrobot {
    fn id(&self) -> &str {
        ID
    }

    fn observation_space(&self) -> &Space {
        &self.observation_space
    }

    fn action_space(&self) -> &Space {
        &self.action_space
    }

    fn reset(&mut self, seed: Option<u64>) -> Result<Vec<f32>, EnvError> {
        if let Some(seed) = seed {
            self.rng = seeded_rng(seed);
        }
        // `uniform(-0.1, 0.1, size=(4,)).astype(np.float32)`
        let rng = &mut self.rng;
        let state: [f32; 4] = std::array::from_fn(|_| uniform(rng, -0.1, 0.1) as f32);
        self.state = Some(state.map(f64::from));
        self.state_is_f32 = true;
        Ok(Self::obs_f32(state))
    }

    fn step(&mut self, action: &Action) -> Result<Step, EnvError> {
        let action = discrete_action(&self.action_space, ID, action)?;
        let s = self.state.ok_or_else(|| reset_needed(ID))?;
        let torque = AVAIL_TORQUE[action];
        // `np.append(s, torque)` is float64 whatever the state's dtype.
        let ns = rk4([s[0], s[1], s[2], s[3], torque], DT);
        let ns = [
            wrap(ns[0], -PI, PI),
            wrap(ns[1], -PI, PI),
            bound(ns[2], -MAX_VEL_1, MAX_VEL_1),
            bound(ns[3], -MAX_VEL_2, MAX_VEL_2),
        ];
        self.state = Some(ns);
        self.state_is_f32 = false;
        let terminated = -ns[0].cos() - (ns[1] + ns[0]).cos() > 1.0;
        Ok(Step {
            obs: Self::obs(ns),
            reward: if terminated { 0.0 } else { -1.0 },
            terminated,
            truncated: false,
        })
    }

    /// `[theta1, theta2, dtheta1, dtheta2]`; empty before the first reset.
    fn state(&self) -> Result<PhysicalState, EnvError> {
        Ok(PhysicalState::Classic {
            state: self.state.map(|s| s.to_vec()).unwrap_or_default(),
        })
    }

    /// Installs a float64 state, as `env.unwrapped.state = np.array(state)`.
    fn set_state(&mut self, state: &PhysicalState) -> Result<Vec<f32>, EnvError> {
        let state = classic_state::<4>(ID, state, LAYOUT)?;
        self.state = Some(state);
        self.state_is_f32 = false;
        Ok(Self::obs(state))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Gymnasium's reset observations (float32 state, NumPy float32 `cos`/`sin`) from the
    /// recorded fixture.
    #[test]
    fn reset_observation_matches_gymnasium() {
        let text = include_str!("../../tests/fixtures/Acrobot-v1.json");
        let v: serde_json::Value = serde_json::from_str(text).expect("fixture parses");
        let f32s = |x: &serde_json::Value| -> Vec<f32> {
            x.as_array()
                .expect("array")
                .iter()
                .map(|x| x.as_f64().expect("number") as f32)
                .collect()
        };
        let mut checked = 0;
        for ep in v["episodes"].as_array().expect("episodes") {
            if ep["reset_state_dtype"] != "float32" {
                continue;
            }
            let s = f32s(&ep["state"]);
            let got = Acrobot::obs_f32([s[0], s[1], s[2], s[3]]);
            let want = f32s(&ep["reset_obs"]);
            let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(
                bits(&got),
                bits(&want),
                "{}: {got:?} vs {want:?}",
                ep["name"]
            );
            checked += 1;
        }
        assert!(checked >= 2);
    }

    #[test]
    fn reset_state_is_float32() {
        let mut env = Acrobot::new();
        env.reset(Some(3)).unwrap();
        let PhysicalState::Classic { state } = env.state().unwrap() else {
            panic!("classic state")
        };
        assert!(state.iter().all(|&x| f64::from(x as f32) == x));
        assert!(state.iter().all(|&x| (-0.1..0.1).contains(&x)));
    }
}
