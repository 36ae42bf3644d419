//! The human saccadic main sequence, as a reference for simulated saccades.
//!
//! - Duration: `D = 2.2·A + 21` ms (A in degrees), the linear fit given by
//!   Carpenter, R. H. S. (1988), *Movements of the Eyes*, 2nd ed., Pion,
//!   London, and widely quoted from there; it holds for roughly 1–50°.
//!   (Taken as quoted; not checked against the book itself.)
//! - Peak velocity: the saturating exponential `V = V_max·(1 − exp(−A/C))`,
//!   the form fitted by Baloh, Sills, Kumley & Honrubia (1975),
//!   *Neurology* 25:1065–1070. The parameters used here are not Baloh's
//!   (which could not be checked): `V_max` = 500 °/s is the asymptotic peak
//!   velocity of horizontal saccades of 40° and larger measured by
//!   Collewijn, Erkelens & Steinman (1988), *J Physiol* 404:157–182
//!   (502 ± 32 °/s); `C` = 11° is the least-squares fit, with that `V_max`,
//!   to the mean horizontal peak velocities of Hopf, Liesenfeld,
//!   Schmidtmann, Ashayer & Pitz (2018), *PLoS ONE*, "Age dependent
//!   normative data of vertical and horizontal reflexive saccades"
//!   (PMC6143243): 213, 352 and 455 °/s for 5°, 15° and 30° targets
//!   ([`HOPF_2018_HORIZONTAL`]). The curve is within 15 % of those means
//!   and within 7 % of the 393 ± 50 °/s of 20° horizontal saccades in
//!   Raab (1985), *J Pediatr Ophthalmol Strabismus* 22:20–22. It is
//!   approximate: it underestimates the smallest saccades most, and
//!   measured peak velocities depend on the recording and on how velocity
//!   is computed (Bahill, Brockenbrough & Troost 1981, *Invest Ophthalmol
//!   Vis Sci* 21:116–125).
//! - Band: ±25 % ([`BAND`]) around either curve, the project's criterion
//!   for a human-like saccade.

use crate::saccade::Saccade;

/// Slope of the duration–amplitude line (ms/deg), Carpenter (1988).
pub const DURATION_SLOPE_MS_PER_DEG: f64 = 2.2;
/// Intercept of the duration–amplitude line (ms), Carpenter (1988).
pub const DURATION_INTERCEPT_MS: f64 = 21.0;
/// Asymptotic peak velocity (deg/s), after Collewijn et al. (1988).
pub const PEAK_VELOCITY_MAX_DEG_S: f64 = 500.0;
/// Amplitude constant of the peak-velocity exponential (deg), fitted to
/// [`HOPF_2018_HORIZONTAL`].
pub const PEAK_VELOCITY_CONSTANT_DEG: f64 = 11.0;
/// Half-width of the human band, as a fraction of the curve (unitless).
pub const BAND: f64 = 0.25;

/// Hopf et al. (2018), horizontal reflexive saccades, all ages: target
/// displacement (deg), mean peak velocity (deg/s), SD (deg/s).
pub const HOPF_2018_HORIZONTAL: [(f64, f64, f64); 3] =
    [(5.0, 213.0, 29.0), (15.0, 352.0, 50.0), (30.0, 455.0, 67.0)];

/// Human saccade duration (ms) at `amplitude_deg` (deg): `2.2·A + 21`.
pub fn duration_ms(amplitude_deg: f64) -> f64 {
    DURATION_SLOPE_MS_PER_DEG * amplitude_deg + DURATION_INTERCEPT_MS
}

/// Human peak velocity (deg/s) at `amplitude_deg` (deg):
/// `500·(1 − exp(−A/11))`.
pub fn peak_velocity_deg_s(amplitude_deg: f64) -> f64 {
    PEAK_VELOCITY_MAX_DEG_S * (1.0 - (-amplitude_deg / PEAK_VELOCITY_CONSTANT_DEG).exp())
}

/// The ±25 % band (deg/s) around [`peak_velocity_deg_s`] at `amplitude_deg` (deg).
pub fn peak_velocity_band_deg_s(amplitude_deg: f64) -> (f64, f64) {
    let v = peak_velocity_deg_s(amplitude_deg);
    ((1.0 - BAND) * v, (1.0 + BAND) * v)
}

/// The ±25 % band (ms) around [`duration_ms`] at `amplitude_deg` (deg).
pub fn duration_band_ms(amplitude_deg: f64) -> (f64, f64) {
    let d = duration_ms(amplitude_deg);
    ((1.0 - BAND) * d, (1.0 + BAND) * d)
}

/// Whether `peak_deg_s` (deg/s) is within ±25 % of the human peak velocity
/// at `amplitude_deg` (deg).
pub fn peak_velocity_in_band(amplitude_deg: f64, peak_deg_s: f64) -> bool {
    let (lo, hi) = peak_velocity_band_deg_s(amplitude_deg);
    (lo..=hi).contains(&peak_deg_s)
}

/// Whether `duration_ms` (ms) is within ±25 % of the human duration at
/// `amplitude_deg` (deg).
pub fn duration_in_band(amplitude_deg: f64, duration_ms: f64) -> bool {
    let (lo, hi) = duration_band_ms(amplitude_deg);
    (lo..=hi).contains(&duration_ms)
}

/// Whether the saccade's peak velocity and duration are both within the
/// human bands at its amplitude.
pub fn in_main_sequence(s: &Saccade) -> bool {
    peak_velocity_in_band(s.amplitude_deg, s.peak_velocity_deg_s)
        && duration_in_band(s.amplitude_deg, s.duration_ms)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn curve_matches_its_sources() {
        for (a, v, _) in HOPF_2018_HORIZONTAL {
            let r = peak_velocity_deg_s(a) / v;
            assert!((0.85..1.15).contains(&r), "{a}°: {r}");
        }
        // Raab (1985): 393 ± 50 °/s at 20°.
        assert!((peak_velocity_deg_s(20.0) / 393.0 - 1.0).abs() < 0.07);
        // Saturates near Collewijn et al.'s 502 ± 32 °/s from 40° on.
        assert!((470.0..534.0).contains(&peak_velocity_deg_s(40.0)));
        assert!((duration_ms(10.0) - 43.0).abs() < 1e-12);
    }
}
