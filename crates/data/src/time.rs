//! UTC timestamps as the recordings and models write them (session ids, sidecars, model provenance), from
//! Unix time with no time-zone database: H. Hinnant's civil-from-days, proleptic Gregorian.

use std::time::{SystemTime, UNIX_EPOCH};

/// Splits Unix seconds into a UTC civil date and time `(year, month, day, hour, minute, second)`.
pub fn utc_parts(unix: i64) -> (i64, u32, u32, u32, u32, u32) {
    let days = unix.div_euclid(86_400);
    let secs = unix.rem_euclid(86_400) as u32;
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = (doy - (153 * mp + 2) / 5 + 1) as u32;
    let m = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
    let y = yoe + era * 400 + i64::from(m <= 2);
    (y, m, d, secs / 3600, secs / 60 % 60, secs % 60)
}

/// `yyyymmddThhmmss` (UTC), as in a session id.
pub fn compact_utc(unix: i64) -> String {
    let (y, mo, d, h, mi, s) = utc_parts(unix);
    format!("{y:04}{mo:02}{d:02}T{h:02}{mi:02}{s:02}")
}

/// RFC 3339 UTC with milliseconds (`2023-11-14T22:13:20.123Z`), for sidecars.
pub fn rfc3339(t: SystemTime) -> String {
    let dur = t.duration_since(UNIX_EPOCH).unwrap_or_default();
    let (y, mo, d, h, mi, s) = utc_parts(dur.as_secs() as i64);
    format!(
        "{y:04}-{mo:02}-{d:02}T{h:02}:{mi:02}:{s:02}.{:03}Z",
        dur.subsec_millis()
    )
}

/// RFC 3339 UTC to the second (`2026-05-01T12:00:00Z`), for model provenance.
pub fn rfc3339_secs(t: SystemTime) -> String {
    let secs = t.duration_since(UNIX_EPOCH).unwrap_or_default().as_secs() as i64;
    let (y, mo, d, h, mi, s) = utc_parts(secs);
    format!("{y:04}-{mo:02}-{d:02}T{h:02}:{mi:02}:{s:02}Z")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn civil_dates_cover_the_epoch_a_leap_day_and_a_year_end() {
        assert_eq!(compact_utc(0), "19700101T000000");
        assert_eq!(compact_utc(951_782_400), "20000229T000000");
        assert_eq!(compact_utc(1_700_000_000), "20231114T221320");
        assert_eq!(
            rfc3339(UNIX_EPOCH + std::time::Duration::from_millis(1_700_000_000_123)),
            "2023-11-14T22:13:20.123Z"
        );
        let at = |s: u64| rfc3339_secs(UNIX_EPOCH + std::time::Duration::from_secs(s));
        assert_eq!(at(0), "1970-01-01T00:00:00Z");
        assert_eq!(at(951_782_400), "2000-02-29T00:00:00Z");
        assert_eq!(at(1_767_225_599), "2025-12-31T23:59:59Z");
    }
}
