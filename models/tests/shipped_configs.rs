//! The shipped structure and model files (configs/) parse, equal the seed's
//! matrices and give the seed's modal properties (Eq. 3.39–3.41).

use rths_models::{
    config::{ModelFile, StructureFile},
    structure::Structure,
};

fn structure(text: &str, name: &str) -> Structure {
    StructureFile::from_toml(text, name)
        .unwrap()
        .structure(name)
        .unwrap()
}

const BASELINE: &str = include_str!("../../configs/structures/baseline-eq-3.39.toml");
const CK: &str = include_str!("../../configs/structures/ck-eq-3.40.toml");
const MCK: &str = include_str!("../../configs/structures/mck-eq-3.41.toml");
const DRAWINGS: &str = include_str!("../../configs/structures/drawings-sec-3.6.1.toml");

#[test]
fn structure_files_equal_the_seed_equations() {
    for (text, preset) in [
        (BASELINE, Structure::baseline_eq_3_39()),
        (CK, Structure::ck_eq_3_40()),
        (MCK, Structure::mck_eq_3_41()),
    ] {
        let s = structure(text, "file");
        for (a, b) in [(&s.m, &preset.m), (&s.c, &preset.c), (&s.k, &preset.k)] {
            assert!((a - b).norm() <= 1e-12 * b.norm());
        }
    }
}

#[test]
fn structure_files_have_the_seed_frequencies_and_damping() {
    // Damping given for the baseline (0.5 %) and MCK models.
    type Case = (&'static str, [f64; 3], Option<[f64; 3]>);
    let cases: [Case; 4] = [
        (BASELINE, [2.918, 7.957, 11.672], Some([0.5, 0.5, 0.5])),
        (DRAWINGS, [2.918, 7.957, 11.672], Some([0.5, 0.5, 0.5])),
        (CK, [2.880, 8.100, 12.350], None),
        (MCK, [2.858, 8.056, 12.292], Some([0.573, 0.212, 0.142])),
    ];
    for (text, f, z) in cases {
        let modes = structure(text, "file").modes().unwrap();
        for i in 0..3 {
            assert!(
                (modes[i].frequency_hz - f[i]).abs() < 0.005,
                "{} vs {}",
                modes[i].frequency_hz,
                f[i]
            );
            if let Some(z) = z {
                assert!((100.0 * modes[i].damping_ratio - z[i]).abs() < 0.01);
            }
        }
    }
}

/// The frame from its drawings (Sec. 3.6.1) is the baseline's M and K
/// (Eq. 3.39a, c) to the printed digits.
#[test]
fn the_frame_from_its_drawings_is_the_baseline_model() {
    let (s, b) = (
        structure(DRAWINGS, "drawings"),
        Structure::baseline_eq_3_39(),
    );
    assert!((&s.m - &b.m).norm() < 1e-9);
    assert!((&s.k - &b.k).amax() < 0.05e3, "{}", s.k);
    let both = format!("mass_unit = \"kg\"\nmass = [[1.0]]\n{DRAWINGS}");
    let e = StructureFile::from_toml(&both, "both.toml")
        .and_then(|f| f.structure("both.toml"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("both.toml") && e.contains("mass"), "{e}");
}

#[test]
fn model_files_parse() {
    for (name, text) in [
        (
            "uncontrolled",
            include_str!("../../configs/models/uncontrolled.toml"),
        ),
        (
            "poff",
            include_str!("../../configs/models/shake-table-poff.toml"),
        ),
        (
            "pon",
            include_str!("../../configs/models/shake-table-pon.toml"),
        ),
        (
            "sa",
            include_str!("../../configs/models/shake-table-sa.toml"),
        ),
        ("rths-sa", include_str!("../../configs/models/rths-sa.toml")),
        (
            "rths-sa-inverse",
            include_str!("../../configs/models/rths-sa-inverse.toml"),
        ),
        (
            "rths-sa-riac",
            include_str!("../../configs/models/rths-sa-riac.toml"),
        ),
        (
            "damper-viscous",
            include_str!("../../configs/models/damper-viscous.toml"),
        ),
    ] {
        let m = ModelFile::from_toml(text, name).unwrap();
        assert_eq!(m.run.rate_hz, 5000.0);
        assert_eq!(m.ground_motion.scale, Some(0.5));
    }
}

#[test]
fn unknown_and_missing_fields_are_named() {
    let text = include_str!("../../configs/models/shake-table-poff.toml");
    let err = ModelFile::from_toml(&text.replace("rate_hz", "rate"), "poff.toml")
        .unwrap_err()
        .to_string();
    assert!(err.contains("poff.toml") && err.contains("rate"), "{err}");
    let err = ModelFile::from_toml(&text.replace("k0 = 1940.41", "k0 = -1.0"), "poff.toml")
        .unwrap_err()
        .to_string();
    assert!(err.contains("damper.parameters.k0"), "{err}");
}

/// The benchmark's damping matrices are its modal damping ratios on M and
/// K (C = MΦ2ZΩΦᵀM for mass-normalised Φ): the structure files' C equals
/// the one rebuilt from the ratios, and the modes are the paper's.
#[test]
fn benchmark_structures_are_classically_damped_at_their_ratios() {
    for (case, zeta, f) in [
        (1, 0.05, [3.6124, 15.9966, 38.0862]),
        (2, 0.04, [3.4443, 15.2521, 36.3137]),
        (3, 0.03, [3.1683, 14.0299, 33.4038]),
        (4, 0.03, [3.6124, 15.9966, 38.0862]),
    ] {
        let path = format!("configs/benchmark/structures/case-{case}.toml");
        let text =
            std::fs::read_to_string(format!("{}/../{path}", env!("CARGO_MANIFEST_DIR"))).unwrap();
        let s = structure(&text, &path);
        let rebuilt = Structure::with_modal_damping(s.m.clone(), s.k.clone(), &[zeta; 3]).unwrap();
        let rel = (&rebuilt.c - &s.c).norm() / s.c.norm();
        assert!(rel < 1e-4, "case {case}: C differs by {rel:e}");
        for (m, f) in s.modes().unwrap().iter().zip(f) {
            // The paper gives the undamped natural frequencies to 4 decimals.
            assert!(
                (m.frequency_hz - f).abs() < 2e-3 * f,
                "case {case}: {} vs {f} Hz",
                m.frequency_hz
            );
            assert!(
                (m.damping_ratio - zeta).abs() < 1e-4,
                "case {case}: ζ {}",
                m.damping_ratio
            );
        }
    }
}
