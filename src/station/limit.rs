//! A token bucket for the station's control routes: a browser (or a script with the token)
//! cannot flood the state model with turns. Ours because it is a dozen lines over times the
//! caller gives; the crates (governor and its actix middleware) bring their own clock.

#[derive(Clone, Debug)]
pub struct TokenBucket {
    rate_per_s: f64,
    burst: f64,
    tokens: f64,
    last_t: Option<f64>,
}

impl TokenBucket {
    /// `rate_per_s` requests a second on average, `burst` at once.
    pub fn new(rate_per_s: f64, burst: u32) -> Self {
        TokenBucket {
            rate_per_s,
            burst: f64::from(burst),
            tokens: f64::from(burst),
            last_t: None,
        }
    }

    /// Whether a request at time `t` (seconds, any monotonic origin) may pass.
    pub fn allow(&mut self, t: f64) -> bool {
        if let Some(last) = self.last_t {
            self.tokens = (self.tokens + (t - last).max(0.0) * self.rate_per_s).min(self.burst);
        }
        self.last_t = Some(t);
        if self.tokens >= 1.0 {
            self.tokens -= 1.0;
            true
        } else {
            false
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_burst_passes_then_only_the_rate() {
        let mut b = TokenBucket::new(2.0, 3);
        let burst: Vec<bool> = (0..5).map(|_| b.allow(0.0)).collect();
        assert_eq!(burst, [true, true, true, false, false]);
        // Half a second at 2 a second earns one.
        assert!(b.allow(0.5));
        assert!(!b.allow(0.5));
        // A long pause refills to the burst, no further.
        let after: Vec<bool> = (0..4).map(|_| b.allow(100.0)).collect();
        assert_eq!(after, [true, true, true, false]);
    }
}
