//! The finger controller: a target opening width -> one force per finger, force-limited.

/// Gains and limits of the two-finger gripper (the Panda hand: two prismatic fingers, each
/// 0 .. 0.04 m from the centre).
#[derive(Clone, Debug, PartialEq)]
pub struct GripperConfig {
    /// Largest opening, m (both fingers at their upper limit).
    pub max_width_m: f64,
    /// Position gain, N per metre of finger error.
    pub kp_n_per_m: f64,
    /// Largest force a finger pushes with, N.
    pub force_limit_n: f64,
}

impl Default for GripperConfig {
    fn default() -> Self {
        // 20 N is robosuite's Panda finger actuator range; at kp 2000 a finger 1 cm from its
        // target already pushes with the full force, so a grasp holds at the limit.
        Self {
            max_width_m: 0.08,
            kp_n_per_m: 2000.0,
            force_limit_n: 20.0,
        }
    }
}

/// P-only finger control with a clamp: the simulator damps the fingers implicitly, since explicit
/// damping destabilises 15 g fingers at a 2 ms step.
#[derive(Clone, Debug)]
pub struct GripperController {
    config: GripperConfig,
}

impl GripperController {
    pub fn new(config: GripperConfig) -> Self {
        Self { config }
    }

    pub fn config(&self) -> &GripperConfig {
        &self.config
    }

    /// robosuite's gripper action (-1 open .. +1 closed, clipped) as a target width, m.
    pub fn width_from_action(&self, action: f64) -> f64 {
        let a = if action.is_finite() {
            action.clamp(-1.0, 1.0)
        } else {
            0.0
        };
        self.config.max_width_m * 0.5 * (1.0 - a)
    }

    /// The gripper action that commands `width_m` (inverse of `width_from_action`).
    pub fn action_from_width(&self, width_m: f64) -> f64 {
        (1.0 - 2.0 * width_m / self.config.max_width_m).clamp(-1.0, 1.0)
    }

    /// Finger forces (N, along each finger's opening axis) toward `target_width_m`, from the two
    /// finger positions (m from the centre). A non-finite target holds the current width.
    pub fn finger_forces(&self, target_width_m: f64, finger_q_m: [f64; 2]) -> [f64; 2] {
        let c = &self.config;
        let target = if target_width_m.is_finite() {
            target_width_m
        } else {
            finger_q_m[0] + finger_q_m[1]
        };
        let target_each = (0.5 * target).clamp(0.0, 0.5 * c.max_width_m);
        finger_q_m.map(|q| {
            let force = c.kp_n_per_m * (target_each - q);
            if force.is_finite() {
                force.clamp(-c.force_limit_n, c.force_limit_n)
            } else {
                0.0
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn action_maps_to_width_and_force_is_limited() {
        let g = GripperController::new(GripperConfig::default());
        assert_eq!(g.width_from_action(-1.0), 0.08);
        assert_eq!(g.width_from_action(1.0), 0.0);
        assert_eq!(g.width_from_action(7.0), 0.0);
        assert!((g.width_from_action(0.0) - 0.04).abs() < 1e-15);
        assert!((g.action_from_width(g.width_from_action(0.3)) - 0.3).abs() < 1e-12);
        // closing on a 4 cm cube: both fingers at 0.02, target 0 -> 40 N clamped to 20 N inward
        assert_eq!(g.finger_forces(0.0, [0.02, 0.02]), [-20.0, -20.0]);
        // 2 mm short of a 6 cm target -> 2000 * 0.001 = 2 N outward each
        let f = g.finger_forces(0.06, [0.029, 0.029]);
        assert!((f[0] - 2.0).abs() < 1e-9 && (f[1] - 2.0).abs() < 1e-9);
        assert_eq!(g.finger_forces(f64::NAN, [0.01, 0.01]), [0.0, 0.0]);
    }
}
