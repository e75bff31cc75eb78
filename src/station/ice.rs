//! The STUN and TURN servers the station's page is given (`GET /api/ice`). A TURN server set
//! with coturn's shared secret (`use-auth-secret`, `static-auth-secret`: the "TURN REST API"
//! of draft-uberti-behave-turn-rest) gets a username and credential made per request that
//! expire after `ttl_s`, so a page that leaks them leaks a day's access, not the server's;
//! one set with a fixed `username` and `credential` passes them on. Pure: the caller gives the
//! time.

use ring::hmac;
use serde::{Deserialize, Serialize};

/// How long a credential made from a shared secret holds by default: a day, coturn's example.
const DEFAULT_TTL_S: u64 = 86_400;

/// A server as the pipeline file names it.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IceServer {
    pub urls: Vec<String>,
    #[serde(default)]
    pub username: Option<String>,
    #[serde(default)]
    pub credential: Option<String>,
    /// coturn's `static-auth-secret`: credentials are made from it per request.
    #[serde(default)]
    pub secret: Option<String>,
    /// Life of a credential made from `secret`, seconds.
    #[serde(default)]
    pub ttl_s: Option<u64>,
}

/// A server as the page's `RTCPeerConnection` takes it (`RTCIceServer`).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PageIceServer {
    pub urls: Vec<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub username: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub credential: Option<String>,
}

impl IceServer {
    /// What is wrong with this entry, if anything.
    pub fn problem(&self) -> Option<String> {
        if let Some(bad) = self.urls.iter().find(|u| {
            !["stun:", "stuns:", "turn:", "turns:"]
                .iter()
                .any(|scheme| u.starts_with(scheme))
        }) {
            return Some(format!(
                "expected stun:, stuns:, turn: or turns: addresses, got {bad:?}"
            ));
        }
        if self.secret.is_some() && (self.username.is_some() || self.credential.is_some()) {
            return Some(
                "a server has a secret (credentials made per page) or a username and credential, not both"
                    .into(),
            );
        }
        if self.ttl_s.is_some() && self.secret.is_none() {
            return Some("ttl_s is the life of credentials made from a secret: give secret".into());
        }
        if self.ttl_s == Some(0) {
            return Some("ttl_s must be at least 1 second".into());
        }
        None
    }

    /// The entry for a page asking at `now_unix` (seconds since 1970).
    pub fn for_page(&self, now_unix: u64) -> PageIceServer {
        let (username, credential) = match &self.secret {
            Some(secret) => {
                let expiry = now_unix + self.ttl_s.unwrap_or(DEFAULT_TTL_S);
                let (u, c) = turn_rest_credential(secret, expiry, "avatar");
                (Some(u), Some(c))
            }
            None => (self.username.clone(), self.credential.clone()),
        };
        PageIceServer {
            urls: self.urls.clone(),
            username,
            credential,
        }
    }
}

/// The TURN REST API's pair: the username `"<expiry>:<user>"` and, as the credential, its
/// HMAC-SHA1 under the shared secret in base64 (what coturn checks with `use-auth-secret`).
pub fn turn_rest_credential(secret: &str, expiry_unix: u64, user: &str) -> (String, String) {
    use base64::Engine;
    let username = format!("{expiry_unix}:{user}");
    let key = hmac::Key::new(hmac::HMAC_SHA1_FOR_LEGACY_USE_ONLY, secret.as_bytes());
    let tag = hmac::sign(&key, username.as_bytes());
    let credential = base64::engine::general_purpose::STANDARD.encode(tag.as_ref());
    (username, credential)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn server(secret: Option<&str>, username: Option<&str>) -> IceServer {
        IceServer {
            urls: vec!["turn:turn.example.org:3478".into()],
            username: username.map(str::to_string),
            credential: username.map(|_| "fixed".to_string()),
            secret: secret.map(str::to_string),
            ttl_s: None,
        }
    }

    #[test]
    fn a_shared_secret_gives_the_credential_coturn_computes() {
        // Expected from Python's hmac and base64 modules, not from this code:
        // base64(hmac.new(b"north-wing-turn-secret", b"1767225600:avatar", sha1).digest()).
        let (u, c) = turn_rest_credential("north-wing-turn-secret", 1_767_225_600, "avatar");
        assert_eq!(u, "1767225600:avatar");
        assert_eq!(c, "ApO4Tg+iAYaSCUC7nAeTnFYytI8=");
    }

    #[test]
    fn a_page_gets_credentials_that_expire_a_day_after_it_asked_or_the_fixed_pair() {
        let made = server(Some("s3cret"), None).for_page(1_000);
        assert_eq!(made.username.as_deref(), Some("87400:avatar"));
        assert_eq!(
            made.credential,
            Some(turn_rest_credential("s3cret", 87_400, "avatar").1)
        );
        let fixed = server(None, Some("robot")).for_page(1_000);
        assert_eq!(fixed.username.as_deref(), Some("robot"));
        assert_eq!(fixed.credential.as_deref(), Some("fixed"));
        let json = serde_json::to_value(&made).unwrap();
        assert!(
            json.get("secret").is_none(),
            "the secret never reaches a page: {json}"
        );
    }

    #[test]
    fn a_secret_beside_a_fixed_pair_or_a_bad_address_is_refused() {
        assert!(server(Some("s"), Some("robot")).problem().is_some());
        let mut bad = server(None, None);
        bad.urls = vec!["http://turn.example.org".into()];
        assert!(bad.problem().unwrap().contains("http://turn.example.org"));
        let mut no_secret = server(None, None);
        no_secret.ttl_s = Some(60);
        assert!(no_secret.problem().is_some());
        assert_eq!(server(Some("s"), None).problem(), None);
    }
}
