//! Microphone array geometry: mic positions in the robot frame (metres, x forward, y left).
//!
//! The geometry is data from the pipeline file or the command line, never a constant in the
//! DSP: [`ArrayGeometry::preset`] knows the ReSpeaker 4-mic layout of docs/design.md section 2, and
//! [`ArrayGeometry::parse_mics`] reads `"x,y,z;x,y,z;..."`.

pub const SPEED_OF_SOUND: f64 = 343.0;

#[derive(Clone, Debug, PartialEq)]
pub struct ArrayGeometry {
    pub mics: Vec<[f64; 3]>,
}

impl ArrayGeometry {
    pub fn preset(name: &str) -> Option<Self> {
        match name {
            "respeaker4" => {
                let r = 0.0406;
                Some(ArrayGeometry {
                    mics: vec![[-r, 0.0, 0.0], [0.0, r, 0.0], [r, 0.0, 0.0], [0.0, -r, 0.0]],
                })
            }
            _ => None,
        }
    }

    pub const PRESETS: &'static [&'static str] = &["respeaker4"];

    /// Reads `"x,y,z;x,y,z;..."` in metres; at least two mics.
    pub fn parse_mics(text: &str) -> Result<Self, String> {
        let mut mics = Vec::new();
        for (i, part) in text.split(';').filter(|p| !p.trim().is_empty()).enumerate() {
            let v: Vec<f64> = part
                .split(',')
                .map(|x| x.trim().parse::<f64>())
                .collect::<Result<_, _>>()
                .map_err(|_| format!("mic {i}: \"{part}\" is not three numbers x,y,z"))?;
            match v.as_slice() {
                [x, y, z] if v.iter().all(|c| c.is_finite()) => mics.push([*x, *y, *z]),
                _ => return Err(format!("mic {i}: \"{part}\" is not three numbers x,y,z")),
            }
        }
        ArrayGeometry::new(mics)
    }

    pub fn new(mics: Vec<[f64; 3]>) -> Result<Self, String> {
        if mics.len() < 2 {
            return Err(format!(
                "an array needs at least 2 mics, got {}",
                mics.len()
            ));
        }
        for (i, a) in mics.iter().enumerate() {
            for (j, b) in mics.iter().enumerate().skip(i + 1) {
                if distance(a, b) < 1e-3 {
                    return Err(format!("mics {i} and {j} are at the same place"));
                }
            }
        }
        Ok(ArrayGeometry { mics })
    }

    /// Every pair (i < j).
    pub fn pairs(&self) -> Vec<(usize, usize)> {
        let n = self.mics.len();
        (0..n)
            .flat_map(|i| (i + 1..n).map(move |j| (i, j)))
            .collect()
    }

    /// Largest distance between two mics.
    pub fn aperture(&self) -> f64 {
        self.pairs()
            .iter()
            .map(|&(i, j)| distance(&self.mics[i], &self.mics[j]))
            .fold(0.0, f64::max)
    }

    /// Arrival time difference t_i - t_j (seconds) for a far source in direction (azimuth,
    /// elevation) in degrees: (r_j - r_i) · u / c.
    pub fn pair_delay(&self, i: usize, j: usize, azimuth_deg: f64, elevation_deg: f64) -> f64 {
        let u = unit(azimuth_deg, elevation_deg);
        let (a, b) = (&self.mics[i], &self.mics[j]);
        ((b[0] - a[0]) * u[0] + (b[1] - a[1]) * u[1] + (b[2] - a[2]) * u[2]) / SPEED_OF_SOUND
    }
}

/// Unit vector toward (azimuth, elevation), degrees, REP 103.
pub fn unit(azimuth_deg: f64, elevation_deg: f64) -> [f64; 3] {
    let (az, el) = (azimuth_deg.to_radians(), elevation_deg.to_radians());
    [el.cos() * az.cos(), el.cos() * az.sin(), el.sin()]
}

pub fn distance(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn respeaker_preset_matches_the_design_card() {
        let g = ArrayGeometry::preset("respeaker4").unwrap();
        assert_eq!(g.mics.len(), 4);
        assert!((g.aperture() - 0.0812).abs() < 1e-4);
        // A source straight ahead (+x) reaches mic2 (r, 0) first: t0 - t2 = 2r / c.
        let d = g.pair_delay(0, 2, 0.0, 0.0);
        assert!((d - 2.0 * 0.0406 / SPEED_OF_SOUND).abs() < 1e-12);
        // Elevation shrinks planar delays by cos(elevation).
        let e = g.pair_delay(0, 2, 0.0, 30.0);
        assert!((e - d * 30f64.to_radians().cos()).abs() < 1e-12);
        assert_eq!(g.pairs().len(), 6);
    }

    #[test]
    fn mic_lists_parse_or_say_what_is_wrong() {
        let g = ArrayGeometry::parse_mics("0,0,0; 0.1,0,0").unwrap();
        assert_eq!(g.mics, vec![[0.0, 0.0, 0.0], [0.1, 0.0, 0.0]]);
        assert!(
            ArrayGeometry::parse_mics("0,0,0")
                .unwrap_err()
                .contains("at least 2 mics")
        );
        assert!(
            ArrayGeometry::parse_mics("0,0;1,1,1")
                .unwrap_err()
                .contains("mic 0")
        );
        assert!(
            ArrayGeometry::parse_mics("0,0,0;0,0,0")
                .unwrap_err()
                .contains("same place")
        );
    }
}
