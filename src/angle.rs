//! Angles in degrees, as the job schema gives them.

/// `sin` and `cos` of an angle in degrees, exact at multiples of 90° (so that θ = 180° gives
/// sin θ = 0 exactly and η32 vanishes to rounding, not to 1e-16 · cos).
pub fn sin_cos_deg(theta_deg: f64) -> (f64, f64) {
    let r = theta_deg.rem_euclid(360.0);
    if r == 0.0 {
        (0.0, 1.0)
    } else if r == 90.0 {
        (1.0, 0.0)
    } else if r == 180.0 {
        (0.0, -1.0)
    } else if r == 270.0 {
        (-1.0, 0.0)
    } else {
        theta_deg.to_radians().sin_cos()
    }
}
