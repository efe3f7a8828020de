//! Shared-secret authentication, as the assist server and the haptic bridge both do it: the secret's text
//! form ([`parse_secret`]: the first line of a file or an environment variable), the constant-time check
//! ([`token_matches`]), and the backoff after failed HELLOs ([`AuthBackoff`]): after the n-th wrong token
//! in a row from one address, that address's next HELLO is not answered before `min(FIRST · 2ⁿ⁻¹, MAX)`
//! has passed since the failure, so guessing the secret costs time that grows with every miss, while
//! other addresses are not slowed. A right token clears the address's record; records are forgotten
//! [`FORGET`] after their last failure, and at most [`MAX_ADDRESSES`] are kept (the oldest goes first).
//! Pure: callers read the files and pass the time in.

use std::collections::HashMap;
use std::net::IpAddr;
use std::time::{Duration, Instant};

use sha2::{Digest, Sha256};

/// The secret in a token file's text (or an environment variable's value): its first line, without
/// surrounding whitespace. `None` when that line is empty.
pub fn parse_secret(text: &str) -> Option<String> {
    let first = text.lines().next().unwrap_or("").trim();
    (!first.is_empty()).then(|| first.to_string())
}

/// Compares two secrets in time independent of where they differ (and of their lengths): both are hashed
/// and the digests compared without an early exit.
pub fn token_matches(given: &str, expected: &str) -> bool {
    let (a, b) = (
        Sha256::digest(given.as_bytes()),
        Sha256::digest(expected.as_bytes()),
    );
    a.iter()
        .zip(b.iter())
        .fold(0u8, |acc, (x, y)| acc | (x ^ y))
        == 0
}

/// The wait after the first failure.
pub const FIRST: Duration = Duration::from_millis(100);
/// The longest wait.
pub const MAX: Duration = Duration::from_secs(5);
/// A record is forgotten this long after its last failure.
pub const FORGET: Duration = Duration::from_secs(600);
/// Most addresses remembered at once.
pub const MAX_ADDRESSES: usize = 10_000;

/// Consecutive failures per address, and when the last one was.
#[derive(Debug, Default)]
pub struct AuthBackoff {
    failures: HashMap<IpAddr, (u32, Instant)>,
}

impl AuthBackoff {
    /// How long a HELLO from `ip` arriving at `now` must wait before it is checked.
    pub fn wait(&self, ip: IpAddr, now: Instant) -> Duration {
        match self.failures.get(&ip) {
            Some(&(n, last)) if now.saturating_duration_since(last) < FORGET => {
                let delay = FIRST
                    .checked_mul(1u32 << (n.clamp(1, 16) - 1))
                    .map_or(MAX, |d| d.min(MAX));
                (last + delay).saturating_duration_since(now)
            }
            _ => Duration::ZERO,
        }
    }

    /// Records a wrong token from `ip` at `now`.
    pub fn failed(&mut self, ip: IpAddr, now: Instant) {
        self.failures
            .retain(|_, (_, last)| now.saturating_duration_since(*last) < FORGET);
        if self.failures.len() >= MAX_ADDRESSES && !self.failures.contains_key(&ip) {
            if let Some(oldest) = self
                .failures
                .iter()
                .min_by_key(|(_, (_, t))| *t)
                .map(|(a, _)| *a)
            {
                self.failures.remove(&oldest);
            }
        }
        let entry = self.failures.entry(ip).or_insert((0, now));
        *entry = (entry.0.saturating_add(1), now);
    }

    /// Checks the token `ip` gave (`None`: it gave none) against `expected` at `now`, and records the
    /// outcome: a wrong or missing token is a failure, a right one clears the address's record.
    pub fn verify(
        &mut self,
        ip: IpAddr,
        given: Option<&str>,
        expected: &str,
        now: Instant,
    ) -> bool {
        let ok = given.is_some_and(|g| token_matches(g, expected));
        if ok {
            self.succeeded(ip);
        } else {
            self.failed(ip, now);
        }
        ok
    }

    /// Records a right token from `ip`: its failures are forgotten.
    pub fn succeeded(&mut self, ip: IpAddr) {
        self.failures.remove(&ip);
    }

    /// Addresses remembered.
    pub fn len(&self) -> usize {
        self.failures.len()
    }

    /// Whether no address is remembered.
    pub fn is_empty(&self) -> bool {
        self.failures.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const A: IpAddr = IpAddr::V4(std::net::Ipv4Addr::new(10, 0, 0, 1));
    const B: IpAddr = IpAddr::V4(std::net::Ipv4Addr::new(10, 0, 0, 2));

    #[test]
    fn a_token_matches_only_the_same_secret() {
        assert!(token_matches("s3cret", "s3cret"));
        assert!(!token_matches("s3cre", "s3cret"));
        assert!(!token_matches("", "s3cret"));
        assert!(!token_matches("s3cret ", "s3cret"));
    }

    #[test]
    fn the_secret_is_the_first_line_trimmed_and_an_empty_one_is_none() {
        assert_eq!(parse_secret("s3cret\nignored\n").as_deref(), Some("s3cret"));
        assert_eq!(parse_secret("  s3cret \r\n").as_deref(), Some("s3cret"));
        assert_eq!(parse_secret("\nsecond"), None);
        assert_eq!(parse_secret(""), None);
    }

    #[test]
    fn each_failure_doubles_the_wait_up_to_the_cap_and_only_for_that_address() {
        let t0 = Instant::now();
        let mut b = AuthBackoff::default();
        assert_eq!(b.wait(A, t0), Duration::ZERO);
        let mut expected = FIRST;
        for _ in 0..10 {
            b.failed(A, t0);
            assert_eq!(b.wait(A, t0), expected);
            expected = (expected * 2).min(MAX);
        }
        assert_eq!(b.wait(A, t0), MAX);
        assert_eq!(
            b.wait(B, t0),
            Duration::ZERO,
            "another address is not slowed"
        );
        // The wait counts from the failure.
        assert_eq!(
            b.wait(A, t0 + Duration::from_secs(2)),
            MAX - Duration::from_secs(2)
        );
        assert_eq!(b.wait(A, t0 + MAX), Duration::ZERO);
    }

    #[test]
    fn verify_counts_a_wrong_or_missing_token_and_a_right_one_clears_the_record() {
        let t0 = Instant::now();
        let mut b = AuthBackoff::default();
        assert!(!b.verify(A, None, "s3cret", t0));
        assert!(!b.verify(A, Some("guess"), "s3cret", t0));
        assert_eq!(b.wait(A, t0), FIRST * 2);
        assert!(b.verify(A, Some("s3cret"), "s3cret", t0));
        assert_eq!(b.wait(A, t0), Duration::ZERO);
        assert!(b.is_empty());
    }

    #[test]
    fn a_right_token_or_ten_quiet_minutes_clear_the_record() {
        let t0 = Instant::now();
        let mut b = AuthBackoff::default();
        b.failed(A, t0);
        b.failed(A, t0);
        b.succeeded(A);
        assert_eq!(b.wait(A, t0), Duration::ZERO);
        b.failed(A, t0);
        b.failed(B, t0);
        assert_eq!(b.len(), 2);
        let later = t0 + FORGET + Duration::from_secs(1);
        b.failed(B, later);
        assert_eq!(b.len(), 1, "A was forgotten");
        assert_eq!(b.wait(B, later), FIRST, "B's count restarted");
    }
}
