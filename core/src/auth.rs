//! The backoff after failed HELLOs: after the n-th wrong token in a row from one address, that address's
//! next HELLO is not answered before `min(FIRST · 2ⁿ⁻¹, MAX)` has passed since the failure, so guessing
//! the shared secret costs time that grows with every miss, while other addresses are not slowed. A right
//! token clears the address's record; records are forgotten [`FORGET`] after their last failure, and at
//! most [`MAX_ADDRESSES`] are kept (the oldest goes first). Pure: the caller passes the time in.

use std::collections::HashMap;
use std::net::IpAddr;
use std::time::{Duration, Instant};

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
