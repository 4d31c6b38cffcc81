//! Every quantity of the Pinocchio 4.1 reference file matches our algorithms to 1e-9 (absolute,
//! relative for magnitudes above 1), for the 7-DoF arm and the 9-DoF arm + fingers.

use ds4d::model::reference::{ReferenceFile, compare_file};
use ds4d::model::{PANDA_URDF, panda_urdf_path};

#[test]
fn every_reference_value_matches_to_1e_9() {
    let fixture = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/panda_pinocchio.json");
    let file = ReferenceFile::read(&fixture).expect("fixture parses");
    let base_dir = panda_urdf_path().parent().unwrap().to_path_buf();
    let reports = compare_file(&file, PANDA_URDF, Some(&base_dir)).expect("models build");
    let names: Vec<_> = reports.iter().map(|r| r.name.as_str()).collect();
    assert_eq!(names, ["arm7", "full9"]);
    for report in &reports {
        let quantities: Vec<_> = report
            .quantities
            .iter()
            .map(|q| q.quantity.as_str())
            .collect();
        for expected in [
            "frame translation",
            "frame rotation",
            "jacobian_hand_tcp_local_world_aligned",
            "rnea_tau",
            "gravity_tau",
            "nonlinear_effects",
            "mass_matrix",
            "aba_qdd",
        ] {
            assert!(
                quantities.contains(&expected),
                "{}: {expected} not compared",
                report.name
            );
        }
        assert_eq!(report.cases, 20);
        for q in &report.quantities {
            eprintln!(
                "{} {:<40} n={:<5} max_abs={:.3e} max_scaled={:.3e}",
                report.name, q.quantity, q.values, q.max_abs, q.max_scaled
            );
            assert!(q.values > 0);
            assert!(
                q.max_scaled < 1e-9,
                "{} {}: error {:e}",
                report.name,
                q.quantity,
                q.max_scaled
            );
        }
    }
}
