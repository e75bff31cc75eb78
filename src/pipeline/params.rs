//! Reading an actor's `params` table into its typed configuration, with positions.
//!
//! Each actor kind reads the keys it knows through [`Params`]; a value of the wrong type, a
//! missing required key, and (in [`Params::finish`]) a key nobody read are reported at their
//! place in the file, with a "did you mean" for misspelt keys.

use super::diag::{Diagnostic, SourceText, did_you_mean};
use serde::de::DeserializeOwned;
use std::collections::BTreeMap;
use std::ops::Range;
use toml::Spanned;

/// The raw `params` table of one actor.
pub type RawParams = BTreeMap<Spanned<String>, Spanned<toml::Value>>;

pub struct Params<'a> {
    source: &'a SourceText,
    actor: &'a str,
    /// Where to point when a required key is missing: the params table, or the actor's header.
    table_span: Range<usize>,
    entries: Vec<(&'a Spanned<String>, &'a Spanned<toml::Value>)>,
    known: Vec<&'static str>,
    /// A required key was missing: which other keys belong is then unclear, so unknown keys
    /// are not reported.
    missing_required: bool,
    /// Where `rate_hz` is, for errors about the rate a kind's parameters cannot go with.
    rate_span: Option<Range<usize>>,
    errors: Vec<Diagnostic>,
}

impl<'a> Params<'a> {
    pub fn new(
        source: &'a SourceText,
        actor: &'a str,
        table_span: Range<usize>,
        raw: Option<&'a RawParams>,
        rate_span: Option<Range<usize>>,
    ) -> Self {
        Params {
            source,
            actor,
            table_span,
            entries: raw.map(|r| r.iter().collect()).unwrap_or_default(),
            known: Vec::new(),
            missing_required: false,
            rate_span,
            errors: Vec::new(),
        }
    }

    fn entry(&self, key: &str) -> Option<&'a Spanned<toml::Value>> {
        self.entries
            .iter()
            .find(|(k, _)| k.get_ref() == key)
            .map(|(_, v)| *v)
    }

    /// The value of `key` if present; a wrong type is reported and gives `None`.
    pub fn optional<T: DeserializeOwned>(&mut self, key: &'static str) -> Option<T> {
        self.known.push(key);
        let value = self.entry(key)?;
        match value.get_ref().clone().try_into::<T>() {
            Ok(v) => Some(v),
            Err(e) => {
                let message = format!(
                    "parameter \"{key}\" of actor \"{}\": {}",
                    self.actor,
                    e.message().trim()
                );
                self.errors.push(self.source.error(value.span(), message));
                None
            }
        }
    }

    pub fn or<T: DeserializeOwned>(&mut self, key: &'static str, default: T) -> T {
        self.optional(key).unwrap_or(default)
    }

    /// The value of `key` (or `default`); one outside `range` is reported at the value, with
    /// `expected` saying what it should be.
    pub fn or_within<T: DeserializeOwned + PartialOrd>(
        &mut self,
        key: &'static str,
        default: T,
        range: std::ops::RangeInclusive<T>,
        expected: &str,
    ) -> T {
        let value = self.or(key, default);
        if !range.contains(&value) {
            self.reject(key, expected);
        }
        value
    }

    /// A key the actor cannot run without; `expected` says what it should hold.
    pub fn required<T: DeserializeOwned>(
        &mut self,
        key: &'static str,
        expected: &str,
    ) -> Option<T> {
        let present = self.entry(key).is_some();
        let value = self.optional(key);
        if !present {
            let message = format!(
                "actor \"{}\" needs parameter \"{key}\" ({expected})",
                self.actor
            );
            self.errors
                .push(self.source.error(self.table_span.clone(), message));
            self.missing_required = true;
        }
        value
    }

    /// The parameters cannot work at the actor's `rate_hz`: report it at the rate.
    pub fn reject_rate(&mut self, message: impl Into<String>) {
        let span = self.rate_span.clone().unwrap_or(self.table_span.clone());
        let message = format!("actor \"{}\": {}", self.actor, message.into());
        self.errors.push(self.source.error(span, message));
    }

    /// A value that parsed but is out of range: report it at the key's value.
    pub fn reject(&mut self, key: &str, message: impl Into<String>) {
        let span = self
            .entry(key)
            .map_or(self.table_span.clone(), |v| v.span());
        let message = format!(
            "parameter \"{key}\" of actor \"{}\": {}",
            self.actor,
            message.into()
        );
        self.errors.push(self.source.error(span, message));
    }

    /// Reports keys that no reader asked for; returns every error found.
    pub fn finish(mut self) -> Vec<Diagnostic> {
        if self.missing_required {
            return self.errors;
        }
        for (key, _) in &self.entries {
            if !self.known.contains(&key.get_ref().as_str()) {
                let known = self.known.clone();
                let hint = did_you_mean(key.get_ref(), known.iter().copied()).or_else(|| {
                    if known.is_empty() {
                        Some("this actor takes no parameters".into())
                    } else {
                        Some(format!("known: {}", known.join(", ")))
                    }
                });
                let message = format!(
                    "actor \"{}\" has no parameter \"{}\"",
                    self.actor,
                    key.get_ref()
                );
                self.errors.push(
                    self.source
                        .error(key.span(), message)
                        .with_optional_hint(hint),
                );
            }
        }
        self.errors
    }
}
