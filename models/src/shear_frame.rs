//! A shear frame from its drawings (the seed builds its baseline model,
//! Eq. 3.39, this way in Sec. 3.6.1): per story the floor mass above it
//! and its columns, each column a flexural member of E, I and length L
//! between rigid floors, 12EI/L³ with both ends fixed (the seed's
//! assumption) or 3EI/L³ with one end pinned. The lumped masses make M diagonal and the story
//! springs make K tridiagonal.

use nalgebra::DMatrix;
use serde::Deserialize;

use crate::{Error, Result};

/// How a column's ends are held.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Fixity {
    /// Both ends fixed against rotation: k = 12EI/L³.
    FixedFixed,
    /// One end pinned: k = 3EI/L³.
    FixedPinned,
}

impl Fixity {
    /// The lateral stiffness coefficient of one column, k·L³/(EI).
    pub fn coefficient(self) -> f64 {
        match self {
            Fixity::FixedFixed => 12.0,
            Fixity::FixedPinned => 3.0,
        }
    }
}

/// One story of the drawings, story 1 (ground to floor 1) first.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StoryPart {
    /// The floor's lumped mass at the top of the story [kg].
    pub floor_mass_kg: f64,
    /// Identical columns in the story.
    pub columns: usize,
    /// Young's modulus of the columns [Pa].
    #[serde(rename = "E_Pa")]
    pub e_pa: f64,
    /// Second moment of area about the bending axis [m⁴]; or give the
    /// rectangular section's `width_m` and `thickness_m` (I = b t³ / 12,
    /// bending across the thickness).
    #[serde(rename = "I_m4", default)]
    pub i_m4: Option<f64>,
    #[serde(default)]
    pub width_m: Option<f64>,
    #[serde(default)]
    pub thickness_m: Option<f64>,
    /// The columns' free length between the floors [m].
    pub length_m: f64,
    pub fixity: Fixity,
}

impl StoryPart {
    /// The second moment of area [m⁴], given or from the section.
    pub fn second_moment(&self, field: &str) -> Result<f64> {
        let positive = |name: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(v)
            } else {
                Err(Error::invalid(
                    format!("{field}.{name}"),
                    format!("must be > 0, got {v}"),
                ))
            }
        };
        match (self.i_m4, self.width_m, self.thickness_m) {
            (Some(i), None, None) => positive("I_m4", i),
            (None, Some(b), Some(t)) => {
                Ok(positive("width_m", b)? * positive("thickness_m", t)?.powi(3) / 12.0)
            }
            _ => Err(Error::invalid(
                field,
                "give the columns' I_m4, or their section's width_m and thickness_m (not both)",
            )),
        }
    }

    /// The story's lateral stiffness, columns · c · E I / L³ [N/m].
    pub fn stiffness(&self, field: &str) -> Result<f64> {
        let i = self.second_moment(field)?;
        for (name, v) in [("E_Pa", self.e_pa), ("length_m", self.length_m)] {
            if !(v.is_finite() && v > 0.0) {
                return Err(Error::invalid(
                    format!("{field}.{name}"),
                    format!("must be > 0, got {v}"),
                ));
            }
        }
        if self.columns == 0 {
            return Err(Error::invalid(
                format!("{field}.columns"),
                "must be at least 1",
            ));
        }
        Ok(self.columns as f64 * self.fixity.coefficient() * self.e_pa * i / self.length_m.powi(3))
    }
}

/// M (diagonal) and K (tridiagonal) of the frame, in SI units: story s's
/// spring k_s joins floor s to floor s − 1 (the ground for s = 1).
pub fn matrices(stories: &[StoryPart], field: &str) -> Result<(DMatrix<f64>, DMatrix<f64>)> {
    let n = stories.len();
    if n == 0 {
        return Err(Error::invalid(field, "must list at least one story"));
    }
    let mut m = DMatrix::zeros(n, n);
    let mut k = DMatrix::zeros(n, n);
    for (s, part) in stories.iter().enumerate() {
        let at = format!("{field}[{s}]");
        if !(part.floor_mass_kg.is_finite() && part.floor_mass_kg > 0.0) {
            return Err(Error::invalid(
                format!("{at}.floor_mass_kg"),
                format!("must be > 0, got {}", part.floor_mass_kg),
            ));
        }
        m[(s, s)] = part.floor_mass_kg;
        let ks = part.stiffness(&at)?;
        k[(s, s)] += ks;
        if s > 0 {
            k[(s - 1, s - 1)] += ks;
            k[(s - 1, s)] -= ks;
            k[(s, s - 1)] -= ks;
        }
    }
    Ok((m, k))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn story(mass: f64, fixity: Fixity) -> StoryPart {
        StoryPart {
            floor_mass_kg: mass,
            columns: 4,
            e_pa: 200e9,
            i_m4: None,
            width_m: Some(0.05),
            thickness_m: Some(0.006),
            length_m: 0.5,
            fixity,
        }
    }

    #[test]
    fn a_fixed_fixed_column_is_twelve_ei_over_l_cubed_and_four_times_a_pinned_one() {
        let s = story(100.0, Fixity::FixedFixed);
        let i = 0.05 * 0.006f64.powi(3) / 12.0;
        let k = s.stiffness("s").unwrap();
        assert!((k - 4.0 * 12.0 * 200e9 * i / 0.125).abs() < 1e-6 * k);
        let p = story(100.0, Fixity::FixedPinned).stiffness("s").unwrap();
        assert!((k / p - 4.0).abs() < 1e-12);
    }

    #[test]
    fn a_uniform_frame_has_the_shear_building_frequencies() {
        // n equal stories: ω_i = 2√(k/m)·sin((2i − 1)π / (2(2n + 1))).
        let n = 5;
        let parts: Vec<StoryPart> = (0..n).map(|_| story(250.0, Fixity::FixedFixed)).collect();
        let (m, k) = matrices(&parts, "stories").unwrap();
        let ks = parts[0].stiffness("s").unwrap();
        let modes = crate::structure::normal_modes(&m, &k).unwrap();
        for (i, (w2, _)) in modes.iter().enumerate() {
            let expected = 2.0
                * (ks / 250.0).sqrt()
                * ((2 * i + 1) as f64 * std::f64::consts::PI / (2.0 * (2 * n + 1) as f64)).sin();
            assert!((w2.sqrt() / expected - 1.0).abs() < 1e-9, "mode {i}");
        }
    }

    #[test]
    fn a_missing_section_is_named() {
        let mut s = story(100.0, Fixity::FixedFixed);
        s.width_m = None;
        let e = s.stiffness("stories[1]").unwrap_err().to_string();
        assert!(e.contains("stories[1]") && e.contains("I_m4"), "{e}");
    }
}
