//! `ds4d bench dynamics`: median time per call of each rigid-body kernel and of one full OSC
//! torque computation on the 7-DoF Panda, against Pinocchio 2.7 (C++, g++ -O3) on this machine
//! class.

use std::hint::black_box;

use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

use super::{Summary, measure};
use crate::control::{OperationalSpaceController, OscConfig};
use crate::model::algo::{self, ReferenceFrame};
use crate::model::{Data, Model};

/// Pinocchio 2.7 per-call times (ns), 7-DoF Panda, measured on the 2-core CI machine class.
pub const PINOCCHIO_REFERENCE_NS: [(&str, f64); 6] = [
    ("fk", 237.0),
    ("frame_jacobian", 367.0),
    ("rnea", 811.0),
    ("crba", 457.0),
    ("aba", 1428.0),
    ("osc", 2462.0),
];

#[derive(Clone, Debug, serde::Serialize)]
pub struct KernelResult {
    pub name: &'static str,
    pub what: &'static str,
    #[serde(flatten)]
    pub summary: Summary,
    pub pinocchio_ns: f64,
    /// ours / Pinocchio: below 1 is faster.
    pub ratio_to_pinocchio: f64,
}

#[derive(Clone, Debug, serde::Serialize)]
pub struct DynamicsReport {
    pub model: String,
    pub nv: usize,
    pub kernels: Vec<KernelResult>,
    /// Where the Pinocchio figures come from.
    pub pinocchio_source: String,
}

/// Pinocchio is not run beside ds4d: its figures are constants, and the report says so.
pub const PINOCCHIO_SOURCE: &str = "constants measured on another machine (Pinocchio 2.7 C++, \
    g++ -O3, on the 2-core CI machine class), not in this run: the ratios compare runs on \
    different machines";

/// Measures every kernel; `samples` batches of `calls_per_sample` calls each.
pub fn run(samples: usize, calls_per_sample: usize) -> DynamicsReport {
    let model = Model::panda_arm7();
    let mut data = Data::new(&model);
    let frame = model
        .frame_index("panda_hand_tcp")
        .expect("Panda has a TCP frame");
    // a fixed pool of random states, cycled, so no call sees constant inputs
    let mut rng = StdRng::seed_from_u64(7);
    let states: Vec<[Vec<f64>; 3]> = (0..64)
        .map(|_| {
            let q = model
                .joints
                .iter()
                .map(|j| rng.random_range(j.lower..=j.upper))
                .collect();
            let v = (0..model.nv).map(|_| rng.random_range(-1.0..1.0)).collect();
            let a = (0..model.nv).map(|_| rng.random_range(-1.0..1.0)).collect();
            [q, v, a]
        })
        .collect();
    let pick = |k: usize| &states[k % states.len()];
    let mut kernels = Vec::new();
    let mut push = |name: &'static str, what: &'static str, summary: Summary| {
        let pinocchio_ns = PINOCCHIO_REFERENCE_NS
            .iter()
            .find(|(n, _)| *n == name)
            .map_or(f64::NAN, |(_, t)| *t);
        kernels.push(KernelResult {
            name,
            what,
            summary,
            pinocchio_ns,
            ratio_to_pinocchio: summary.median_ns / pinocchio_ns,
        });
    };
    push(
        "fk",
        "forward kinematics, every body",
        measure(samples, calls_per_sample, |k| {
            algo::forward_kinematics(&model, &mut data, black_box(&pick(k)[0]));
            black_box(&data.world_from_body);
        }),
    );
    push(
        "frame_jacobian",
        "kinematics + panda_hand_tcp Jacobian (world-aligned)",
        measure(samples, calls_per_sample, |k| {
            black_box(algo::compute_frame_jacobian(
                &model,
                &mut data,
                black_box(&pick(k)[0]),
                frame,
                ReferenceFrame::LocalWorldAligned,
            ));
        }),
    );
    push(
        "rnea",
        "inverse dynamics",
        measure(samples, calls_per_sample, |k| {
            let [q, v, a] = pick(k);
            black_box(algo::rnea(
                &model,
                &mut data,
                black_box(q),
                black_box(v),
                black_box(a),
            ));
        }),
    );
    push(
        "crba",
        "joint-space inertia matrix",
        measure(samples, calls_per_sample, |k| {
            black_box(algo::crba(&model, &mut data, black_box(&pick(k)[0])));
        }),
    );
    push(
        "aba",
        "forward dynamics",
        measure(samples, calls_per_sample, |k| {
            let [q, v, tau] = pick(k);
            black_box(algo::aba(
                &model,
                &mut data,
                black_box(q),
                black_box(v),
                black_box(tau),
            ));
        }),
    );
    let mut controller = OperationalSpaceController::new(model.clone(), OscConfig::default())
        .expect("Panda controller");
    let goal = controller
        .ee_pose(&crate::control::PANDA_REST_POSTURE)
        .expect("rest posture is valid");
    controller.set_goal(goal).expect("finite goal");
    push(
        "osc",
        "full OSC torques: CRBA + RNEA + Jacobian + Cholesky + task inertia + torque",
        measure(samples, calls_per_sample, |k| {
            let [q, v, _] = pick(k);
            black_box(controller.compute_torques(black_box(q), black_box(v)).ok());
        }),
    );
    DynamicsReport {
        model: "panda arm7 (fingers locked)".into(),
        nv: model.nv,
        kernels,
        pinocchio_source: PINOCCHIO_SOURCE.into(),
    }
}

impl DynamicsReport {
    pub fn to_text(&self) -> String {
        let mut out = format!(
            "ds4d bench dynamics: {} (nv = {}), median ns per call\n",
            self.model, self.nv
        );
        out += &format!(
            "{:<16} {:>10} {:>10} {:>10} {:>13} {:>8}\n",
            "kernel", "median", "p10", "p90", "pinocchio 2.7", "ratio"
        );
        for k in &self.kernels {
            out += &format!(
                "{:<16} {:>10.0} {:>10.0} {:>10.0} {:>13.0} {:>8.2}\n",
                k.name,
                k.summary.median_ns,
                k.summary.p10_ns,
                k.summary.p90_ns,
                k.pinocchio_ns,
                k.ratio_to_pinocchio
            );
        }
        out += "ratio = ours / Pinocchio (below 1: faster)\n";
        out += &format!("pinocchio figures: {}\n", self.pinocchio_source);
        out
    }
}
