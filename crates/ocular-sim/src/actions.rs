//! Muscle actions in anatomical terms: how far one muscle, excited alone from
//! rest, turns its eye (abduction, elevation, intorsion), relative to the same
//! run with every muscle at its default activation.

use ocular_model::Model;

use crate::{step, Data, SimError};

/// Rotation of one eye in anatomical terms, degrees (Euler angles of the
/// model's body-fixed X-Y-Z sequence, signs made anatomical per eye).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Anatomical {
    /// Positive away from the nose.
    pub abduction_deg: f64,
    /// Positive up.
    pub elevation_deg: f64,
    /// Positive when the top of the globe turns toward the nose.
    pub intorsion_deg: f64,
}

impl std::ops::Sub for Anatomical {
    type Output = Anatomical;
    fn sub(self, o: Anatomical) -> Anatomical {
        Anatomical {
            abduction_deg: self.abduction_deg - o.abduction_deg,
            elevation_deg: self.elevation_deg - o.elevation_deg,
            intorsion_deg: self.intorsion_deg - o.intorsion_deg,
        }
    }
}

/// Which eye a muscle or joint belongs to, from the paper model's naming
/// (leading `r` / `l`).
pub fn is_right(name: &str) -> bool {
    name.starts_with('r')
}

/// Anatomical angles of both eyes: (right, left). Uses the paper model's
/// coordinates `{r,l}in_ex_cyclotorsion`, `{r,l}ab_ad_duction`,
/// `{r,l}infra_supra_duction`; `None` if the model lacks them.
pub fn eye_angles(model: &Model, d: &Data) -> Option<(Anatomical, Anatomical)> {
    let get = |n: &str| {
        model
            .coordinate_index(n)
            .map(|i| d.coordinate_value(model, i).to_degrees())
    };
    let right = Anatomical {
        abduction_deg: -get("rab_ad_duction")?,
        elevation_deg: get("rinfra_supra_duction")?,
        intorsion_deg: -get("rin_ex_cyclotorsion")?,
    };
    let left = Anatomical {
        abduction_deg: get("lab_ad_duction")?,
        elevation_deg: get("linfra_supra_duction")?,
        intorsion_deg: get("lin_ex_cyclotorsion")?,
    };
    Some((right, left))
}

/// Runs `steps` control steps with muscle `muscle` at `excitation` and every
/// other muscle at its default activation; returns the change of both eyes'
/// angles relative to the run with all muscles at their default activation.
pub fn single_muscle_action(
    model: &Model,
    muscle: usize,
    excitation: f64,
    steps: usize,
) -> Result<Option<(Anatomical, Anatomical)>, SimError> {
    let base: Vec<f64> = model.muscles.iter().map(|m| m.default_activation).collect();
    let mut on = base.clone();
    on[muscle] = excitation;
    let run = |u: &[f64]| -> Result<Data, SimError> {
        let mut d = Data::new(model);
        d.set_excitations(model, u)?;
        for _ in 0..steps {
            step(model, &mut d)?;
        }
        Ok(d)
    };
    let (a, b) = (run(&on)?, run(&base)?);
    Ok(match (eye_angles(model, &a), eye_angles(model, &b)) {
        (Some((ra, la)), Some((rb, lb))) => Some((ra - rb, la - lb)),
        _ => None,
    })
}
