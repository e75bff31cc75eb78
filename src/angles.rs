//! Circular arithmetic on degrees (docs/design.md section 1): angles in [0, 360), rotations as signed
//! shortest deltas in (-180, 180], means as circular means. Never average raw degrees.

/// An angle in [0, 360).
pub fn wrap_360(a: f64) -> f64 {
    let w = a.rem_euclid(360.0);
    if w >= 360.0 { 0.0 } else { w }
}

/// Signed shortest rotation from `from` to `to`, in (-180, 180].
pub fn wrap_delta(to: f64, from: f64) -> f64 {
    let d = (to - from).rem_euclid(360.0);
    if d > 180.0 { d - 360.0 } else { d }
}

/// Circular mean of angles in degrees, or `None` if they cancel out (or there are none).
pub fn circular_mean(angles: impl IntoIterator<Item = f64>) -> Option<f64> {
    let (mut s, mut c) = (0.0, 0.0);
    for a in angles {
        s += a.to_radians().sin();
        c += a.to_radians().cos();
    }
    (s.hypot(c) > 1e-9).then(|| wrap_360(s.atan2(c).to_degrees()))
}

/// The narrowest arc that holds every angle, degrees (0 for one angle or none): 360 less the
/// widest gap between neighbours round the circle.
pub fn arc_spread(angles: impl IntoIterator<Item = f64>) -> f64 {
    let mut a: Vec<f64> = angles.into_iter().map(wrap_360).collect();
    if a.len() < 2 {
        return 0.0;
    }
    a.sort_by(f64::total_cmp);
    let widest_gap = a
        .windows(2)
        .map(|w| w[1] - w[0])
        .chain(std::iter::once(a[0] + 360.0 - a[a.len() - 1]))
        .fold(0.0, f64::max);
    360.0 - widest_gap
}

/// Interpolates between two angles along the short way, `f` in [0, 1].
pub fn lerp_angle(a: f64, b: f64, f: f64) -> f64 {
    wrap_360(a + wrap_delta(b, a) * f)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wrapping_takes_the_short_way_round() {
        assert_eq!(wrap_delta(10.0, 350.0), 20.0);
        assert_eq!(wrap_delta(350.0, 10.0), -20.0);
        assert_eq!(wrap_delta(180.0, 0.0), 180.0);
        assert_eq!(wrap_delta(0.0, 180.0), 180.0);
        assert_eq!(wrap_360(-90.0), 270.0);
        assert_eq!(wrap_360(720.0), 0.0);
    }

    #[test]
    fn the_spread_is_the_narrowest_arc_holding_every_angle() {
        assert!((arc_spread([350.0, 20.0]) - 30.0).abs() < 1e-9);
        assert!((arc_spread([0.0, 120.0, 240.0]) - 240.0).abs() < 1e-9);
        assert!((arc_spread([10.0, 100.0, 40.0]) - 90.0).abs() < 1e-9);
        assert_eq!(arc_spread([42.0]), 0.0);
    }

    #[test]
    fn the_circular_mean_of_angles_across_zero_is_near_zero() {
        let m = circular_mean([350.0, 10.0]).unwrap();
        assert!(wrap_delta(m, 0.0).abs() < 1e-9, "{m}");
        let m = circular_mean([80.0, 100.0, 90.0]).unwrap();
        assert!((m - 90.0).abs() < 1e-9);
        assert_eq!(circular_mean([0.0, 180.0]), None);
        assert_eq!(circular_mean([]), None);
        assert!(
            (lerp_angle(350.0, 10.0, 0.5) - 0.0).abs() < 1e-9
                || (lerp_angle(350.0, 10.0, 0.5) - 360.0).abs() < 1e-9
        );
    }
}
