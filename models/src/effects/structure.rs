//! The structural effects (`story_stiffness`, `floor_mass`,
//! `modal_damping`, `sensor_mass`, and the appended DOFs `appendage` and
//! `base_flexibility`) applied to M, C and K.

use nalgebra::DMatrix;

use super::{Effect, check_index};
use crate::{
    Error, Result,
    structure::{Structure, normal_modes},
};

/// Story stiffness k_s of a shear frame read off K: k_{s+1} = −K[s][s+1],
/// k_1 = K[0][0] − k_2 (exact for a shear building; for an identified full K
/// the tridiagonal part).
pub fn story_stiffnesses(k: &DMatrix<f64>) -> Vec<f64> {
    let n = k.nrows();
    let mut ks = vec![0.0; n];
    for s in 1..n {
        ks[s] = -k[(s - 1, s)];
    }
    ks[0] = k[(0, 0)] - if n > 1 { ks[1] } else { 0.0 };
    ks
}

/// Adds (factor − 1)·k_s·b bᵀ for story s (b = e_s − e_{s−1}).
fn scale_story(k: &mut DMatrix<f64>, story: usize, factor: f64) {
    let ks = story_stiffnesses(k)[story - 1];
    let d = (factor - 1.0) * ks;
    let i = story - 1;
    k[(i, i)] += d;
    if i > 0 {
        k[(i - 1, i - 1)] += d;
        k[(i - 1, i)] -= d;
        k[(i, i - 1)] -= d;
    }
}

/// Sets the damping ratio of mode `mode` of the undamped eigenproblem: with
/// mass-normalized φ, C' = C + (2ζω − φᵀCφ)·Mφ φᵀM changes that mode's
/// diagonal modal damping only (the others stay, by M-orthogonality).
fn set_modal_damping(s: &Structure, mode: usize, ratio: f64) -> Result<DMatrix<f64>> {
    let (w2, phi) = normal_modes(&s.m, &s.k)?
        .into_iter()
        .nth(mode - 1)
        .ok_or_else(|| {
            Error::invalid(
                "modal_damping.mode",
                format!("the structure has {} modes, no mode {mode}", s.dofs()),
            )
        })?;
    let omega = w2.max(0.0).sqrt();
    let current = (phi.transpose() * &s.c * &phi)[(0, 0)];
    let mphi = &s.m * &phi;
    Ok(&s.c + (2.0 * ratio * omega - current) * &mphi * mphi.transpose())
}

/// Appends a DOF of mass m_a = ratio·M[i][i] tied to floor i by
/// k_a = m_a·ω_a² and c_a = 2ζ_a·m_a·ω_a: M gains m_a on its new diagonal,
/// K and C gain k·(e_i − e_a)(e_i − e_a)ᵀ. The appended DOF's coordinate
/// is, like the floors', relative to the ground.
fn append_oscillator(s: &mut Structure, floor: usize, ratio: f64, f_hz: f64, zeta: f64) {
    let n = s.dofs();
    let (i, a) = (floor - 1, n);
    let ma = ratio * s.m[(i, i)];
    let w = 2.0 * std::f64::consts::PI * f_hz;
    let grow = |x: &DMatrix<f64>| x.clone().resize(n + 1, n + 1, 0.0);
    let (mut m, mut c, mut k) = (grow(&s.m), grow(&s.c), grow(&s.k));
    m[(a, a)] = ma;
    // The appended mass feels the ground like the floors do.
    let ground_mass = s.ground_mass.as_ref().map(|g| {
        let mut g = grow(g);
        g[(a, a)] = ma;
        g
    });
    for (mat, v) in [(&mut k, ma * w * w), (&mut c, 2.0 * zeta * ma * w)] {
        mat[(i, i)] += v;
        mat[(a, a)] += v;
        mat[(i, a)] -= v;
        mat[(a, i)] -= v;
    }
    *s = Structure {
        m,
        c,
        k,
        ground_mass,
    };
}

/// Appends a base DOF b under story 1: mass m_b = mass_ratio·M[0][0] on
/// a spring k_b = stiffness_ratio·k₁ to the ground, with the dashpot
/// 2ζ√(k_b m_b). Story 1 then spans floor 1 and the base: its spring k₁
/// moves from the ground to b (K[0][0] keeps k₁ + k₂, K[0][b] = −k₁,
/// K[b][b] = k₁ + k_b). The frame's own damping stays as it is.
fn append_base(s: &mut Structure, mass_ratio: f64, stiffness_ratio: f64, zeta: f64) {
    let n = s.dofs();
    let b = n;
    let k1 = story_stiffnesses(&s.k)[0];
    let mb = mass_ratio * s.m[(0, 0)];
    let kb = stiffness_ratio * k1;
    let grow = |x: &DMatrix<f64>| x.clone().resize(n + 1, n + 1, 0.0);
    let (mut m, mut c, mut k) = (grow(&s.m), grow(&s.c), grow(&s.k));
    m[(b, b)] = mb;
    k[(0, b)] = -k1;
    k[(b, 0)] = -k1;
    k[(b, b)] = k1 + kb;
    c[(b, b)] = 2.0 * zeta * (kb * mb).sqrt();
    let ground_mass = s.ground_mass.as_ref().map(|g| {
        let mut g = grow(g);
        g[(b, b)] = mb;
        g
    });
    *s = Structure {
        m,
        c,
        k,
        ground_mass,
    };
}

/// How many DOFs `appendage` and `base_flexibility` effects append to the
/// frame.
pub fn appendages(effects: &[Effect]) -> usize {
    effects
        .iter()
        .filter(|e| matches!(e, Effect::Appendage { .. } | Effect::BaseFlexibility { .. }))
        .count()
}

/// The structure with the structural effects applied in file order, the
/// appended DOFs last, the base before the appendages (so that a story or
/// floor effect reads the frame's own K and M, not an appended spring).
pub fn apply_structure(structure: &Structure, effects: &[Effect]) -> Result<Structure> {
    let mut s = structure.clone();
    let n = s.dofs();
    for e in effects {
        match e {
            &Effect::StoryStiffness { story, factor } => {
                check_index("story_stiffness.story", story, "story", n)?;
                scale_story(&mut s.k, story, factor);
            }
            Effect::SensorMass { floors, mass_kg } => {
                for &floor in floors {
                    check_index("sensor_mass.floors", floor, "floor", n)?;
                    s.m[(floor - 1, floor - 1)] += mass_kg;
                    if let Some(g) = s.ground_mass.as_mut() {
                        g[(floor - 1, floor - 1)] += mass_kg;
                    }
                }
            }
            &Effect::FloorMass { floor, factor } => {
                check_index("floor_mass.floor", floor, "floor", n)?;
                // S M S with S = diag(…, √factor, …): symmetric, definite, and
                // M[i][i]·factor for a lumped mass.
                let i = floor - 1;
                let r = factor.sqrt();
                for j in 0..s.dofs() {
                    s.m[(i, j)] *= r;
                    s.m[(j, i)] *= r;
                }
            }
            &Effect::ModalDamping { mode, ratio } => {
                check_index("modal_damping.mode", mode, "mode", n)?;
                s.c = set_modal_damping(&s, mode, ratio)?;
            }
            _ => {}
        }
    }
    // The base first, so that it reads story 1 off the frame's own K.
    for e in effects {
        if let Effect::BaseFlexibility {
            mass_ratio,
            stiffness_ratio,
            damping,
        } = *e
        {
            append_base(&mut s, mass_ratio, stiffness_ratio, damping);
        }
    }
    for e in effects {
        if let Effect::Appendage {
            floor,
            mass_ratio,
            frequency_hz,
            damping,
        } = *e
        {
            check_index("appendage.floor", floor, "floor", n)?;
            append_oscillator(&mut s, floor, mass_ratio, frequency_hz, damping);
        }
    }
    let ground_mass = s.ground_mass.take();
    Ok(Structure {
        ground_mass,
        ..Structure::new(s.m, s.c, s.k)?
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn story_stiffness_of_a_shear_building_scales_that_story_only() {
        let (k1, k2, k3) = (3.0, 2.0, 1.0);
        let k =
            DMatrix::from_row_slice(3, 3, &[k1 + k2, -k2, 0.0, -k2, k2 + k3, -k3, 0.0, -k3, k3]);
        assert_eq!(story_stiffnesses(&k), vec![k1, k2, k3]);
        let mut k2x = k.clone();
        scale_story(&mut k2x, 2, 0.5);
        assert_eq!(story_stiffnesses(&k2x), vec![k1, 1.0, k3]);
    }

    #[test]
    fn modal_damping_sets_the_ratio_of_one_mode() {
        let s = Structure::baseline_eq_3_39();
        let before = s.modes().unwrap();
        let e = [Effect::ModalDamping {
            mode: 1,
            ratio: 0.03,
        }];
        let after = apply_structure(&s, &e).unwrap().modes().unwrap();
        assert!((after[0].damping_ratio - 0.03).abs() < 2e-4, "{after:?}");
        for i in 1..3 {
            assert!((after[i].damping_ratio - before[i].damping_ratio).abs() < 2e-4);
            assert!((after[i].frequency_hz - before[i].frequency_hz).abs() < 1e-3);
        }
    }

    #[test]
    fn an_appendage_on_a_rigid_base_has_its_own_frequency() {
        // A 25 Hz, 1 % appendage, far above the frame: a mode near 25 Hz with its
        // damping ratio, the frame's modes nearly unchanged (mass ratio
        // small, frequencies apart).
        let s = Structure::mck_eq_3_41();
        let e = [Effect::Appendage {
            floor: 3,
            mass_ratio: 0.01,
            frequency_hz: 25.0,
            damping: 0.02,
        }];
        let with = apply_structure(&s, &e).unwrap();
        assert_eq!(with.dofs(), 4);
        let (before, after) = (s.modes().unwrap(), with.modes().unwrap());
        assert_eq!(after.len(), 4);
        let top = after[3];
        // Fixed-base 25 Hz, raised a little by the floor's own flexibility.
        assert!((top.frequency_hz - 25.0).abs() < 0.5, "{top:?}");
        assert!((top.damping_ratio - 0.02).abs() < 0.002, "{top:?}");
        for i in 0..3 {
            let r = after[i].frequency_hz / before[i].frequency_hz;
            assert!((r - 1.0).abs() < 0.01, "mode {i}: {r}");
        }
        // Tuned to the first mode, it splits it in two around it (Den
        // Hartog): one below, one above.
        let f1 = before[0].frequency_hz;
        let tuned = apply_structure(
            &s,
            &[Effect::Appendage {
                floor: 3,
                mass_ratio: 0.05,
                frequency_hz: f1,
                damping: 0.0,
            }],
        )
        .unwrap()
        .modes()
        .unwrap();
        assert!(tuned[0].frequency_hz < 0.95 * f1 && tuned[1].frequency_hz > 1.05 * f1);
        assert!(tuned[1].frequency_hz < before[1].frequency_hz);
    }

    #[test]
    fn floor_mass_lowers_the_frequencies() {
        let s = Structure::mck_eq_3_41();
        let heavier = apply_structure(
            &s,
            &[Effect::FloorMass {
                floor: 3,
                factor: 1.2,
            }],
        )
        .unwrap();
        assert!((heavier.m[(2, 2)] - 1.2 * s.m[(2, 2)]).abs() < 1e-9);
        assert!(heavier.modes().unwrap()[0].frequency_hz < s.modes().unwrap()[0].frequency_hz);
    }
}
