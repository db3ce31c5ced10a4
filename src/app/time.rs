//! Wall-clock times: when a cycle was received, when a prognosis was computed, and the
//! `since`/`until` ranges of the history lists.
//!
//! The store writes times as UTC RFC 3339 text with millisecond precision
//! (`2026-01-02T03:04:05.678Z`, one fixed width, so text order is time order); REST speaks the
//! same text, gRPC a `google.protobuf.Timestamp` (seconds and nanoseconds since the epoch).
//! [`UtcTime`] is the one type between them: it parses any RFC 3339 time (any offset, any
//! fraction) and renders the store's form.

use super::AppError;

/// An instant, UTC, with nanosecond precision, within the years 0001-9999 (what RFC 3339
/// can write).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct UtcTime {
    /// Seconds since 1970-01-01T00:00:00Z.
    seconds: i64,
    /// Nanoseconds within the second, 0..10⁹.
    nanos: u32,
}

/// Seconds since the epoch of 0001-01-01T00:00:00Z.
const MIN_SECONDS: i64 = -62_135_596_800;
/// Seconds since the epoch of 10000-01-01T00:00:00Z (exclusive).
const END_SECONDS: i64 = 253_402_300_800;

/// Days since 1970-01-01 of a civil date (Howard Hinnant's `days_from_civil`).
fn days_from_civil(y: i64, m: i64, d: i64) -> i64 {
    let (yy, mm) = if m <= 2 { (y - 1, m + 9) } else { (y, m - 3) };
    let era = yy.div_euclid(400);
    let yoe = yy - era * 400;
    let doy = (153 * mm + 2) / 5 + d - 1;
    let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
    era * 146_097 + doe - 719_468
}

/// The civil date (y, m, d) of a day since 1970-01-01 (Hinnant's `civil_from_days`).
fn civil_from_days(z: i64) -> (i64, i64, i64) {
    let z = z + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    (yoe + era * 400 + i64::from(m <= 2), m, d)
}

fn days_in_month(y: i64, m: i64) -> i64 {
    match m {
        2 if (y % 4 == 0 && y % 100 != 0) || y % 400 == 0 => 29,
        2 => 28,
        4 | 6 | 9 | 11 => 30,
        _ => 31,
    }
}

impl UtcTime {
    /// From seconds and nanoseconds since the epoch (a protobuf Timestamp); `None` outside
    /// 0001-9999 or with nanoseconds outside 0..10⁹.
    pub fn from_unix(seconds: i64, nanos: i32) -> Option<Self> {
        let nanos = u32::try_from(nanos).ok().filter(|n| *n < 1_000_000_000)?;
        (MIN_SECONDS..END_SECONDS)
            .contains(&seconds)
            .then_some(Self { seconds, nanos })
    }

    /// Seconds since the epoch.
    pub fn unix_seconds(self) -> i64 {
        self.seconds
    }

    /// Nanoseconds within the second.
    pub fn subsec_nanos(self) -> u32 {
        self.nanos
    }

    /// Parses an RFC 3339 date-time: `YYYY-MM-DDTHH:MM:SS[.fraction](Z|±HH:MM)` (`t`/`z` in
    /// lower case and a space for the `T` are accepted, as RFC 3339 allows). A fraction
    /// beyond nanoseconds is truncated; a leap second (`:60`) is read as the next second.
    /// `None` for anything else, an impossible date (`02-30`) included.
    pub fn parse_rfc3339(s: &str) -> Option<Self> {
        let b = s.as_bytes();
        if b.len() < 20
            || b[4] != b'-'
            || b[7] != b'-'
            || !matches!(b[10], b'T' | b't' | b' ')
            || b[13] != b':'
            || b[16] != b':'
        {
            return None;
        }
        let num = |r: std::ops::Range<usize>| -> Option<i64> {
            let part = s.get(r)?;
            part.bytes()
                .all(|c| c.is_ascii_digit())
                .then(|| part.parse().ok())
                .flatten()
        };
        let (y, mo, d) = (num(0..4)?, num(5..7)?, num(8..10)?);
        let (h, mi, sec) = (num(11..13)?, num(14..16)?, num(17..19)?);
        if y < 1 || !(1..=12).contains(&mo) || d < 1 || d > days_in_month(y, mo) {
            return None;
        }
        if h > 23 || mi > 59 || sec > 60 {
            return None;
        }
        let mut rest = &s[19..];
        let mut nanos = 0u32;
        if let Some(frac) = rest.strip_prefix('.') {
            let digits = frac.bytes().take_while(u8::is_ascii_digit).count();
            if digits == 0 {
                return None;
            }
            let mut padded: String = frac[..digits.min(9)].to_owned();
            while padded.len() < 9 {
                padded.push('0');
            }
            nanos = padded.parse().ok()?;
            rest = &frac[digits..];
        }
        let offset = match rest.as_bytes() {
            [b'Z' | b'z'] => 0,
            [sign @ (b'+' | b'-'), h1, h2, b':', m1, m2] => {
                let two = |a: u8, b: u8| -> Option<i64> {
                    (a.is_ascii_digit() && b.is_ascii_digit())
                        .then(|| i64::from(a - b'0') * 10 + i64::from(b - b'0'))
                };
                let (oh, om) = (two(*h1, *h2)?, two(*m1, *m2)?);
                if oh > 23 || om > 59 {
                    return None;
                }
                let sign = if *sign == b'-' { -1 } else { 1 };
                sign * (oh * 3600 + om * 60)
            }
            _ => return None,
        };
        let seconds = days_from_civil(y, mo, d) * 86_400 + h * 3600 + mi * 60 + sec - offset;
        Self::from_unix(seconds, i32::try_from(nanos).ok()?)
    }

    /// Parses a client's `field` (a query parameter such as `since`).
    ///
    /// # Errors
    /// [`AppError::InvalidInput`] on `field`, with an example of the format.
    pub fn parse_field(field: &str, s: &str) -> Result<Self, AppError> {
        Self::parse_rfc3339(s).ok_or_else(|| {
            // `+` in a query string decodes to a space: the commonest way to get this wrong.
            let hint = if s.get(11..).is_some_and(|rest| rest.contains(' ')) {
                " (a '+' offset must be sent as %2B in a query string)"
            } else {
                ""
            };
            AppError::invalid(
                field,
                format!(
                    "{:?} is not an RFC 3339 time such as 2026-01-02T03:04:05Z or \
                     2026-01-02T04:04:05.5+01:00{hint}",
                    super::error::clip(s)
                ),
            )
        })
    }

    /// The store's text of this time rounded up to the millisecond: a stored time `t`
    /// (milliseconds) is ≥ this instant exactly when `t ≥` the rounded one, and likewise for
    /// `<`, so the store can compare its text columns with it.
    pub fn store_key(self) -> String {
        let mut seconds = self.seconds;
        let mut millis = self.nanos.div_ceil(1_000_000);
        if millis == 1000 {
            seconds += 1;
            millis = 0;
        }
        Self::render(seconds, millis)
    }

    /// RFC 3339 in the store's form, truncated to the millisecond.
    pub fn to_rfc3339(self) -> String {
        Self::render(self.seconds, self.nanos / 1_000_000)
    }

    fn render(seconds: i64, millis: u32) -> String {
        let (days, secs) = (seconds.div_euclid(86_400), seconds.rem_euclid(86_400));
        let (y, m, d) = civil_from_days(days);
        format!(
            "{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}.{millis:03}Z",
            secs / 3600,
            secs % 3600 / 60,
            secs % 60
        )
    }
}

/// A wall-clock range of a history list: `since` inclusive, `until` exclusive, either open.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct TimeRange {
    /// Only items at or after this time.
    pub since: Option<UtcTime>,
    /// Only items before this time.
    pub until: Option<UtcTime>,
}

impl TimeRange {
    /// The range, checked: `until` must be later than `since`.
    ///
    /// # Errors
    /// [`AppError::InvalidInput`] on `until`.
    pub fn new(since: Option<UtcTime>, until: Option<UtcTime>) -> Result<Self, AppError> {
        if let (Some(s), Some(u)) = (since, until)
            && u <= s
        {
            return Err(AppError::invalid(
                "until",
                format!(
                    "must be later than since ({}): since is inclusive, until exclusive",
                    s.to_rfc3339()
                ),
            ));
        }
        Ok(Self { since, until })
    }

    /// The range of the REST query parameters `since` and `until` (RFC 3339).
    ///
    /// # Errors
    /// [`AppError::InvalidInput`] naming the parameter.
    pub fn parse(since: Option<&str>, until: Option<&str>) -> Result<Self, AppError> {
        Self::new(
            since
                .map(|s| UtcTime::parse_field("since", s))
                .transpose()?,
            until
                .map(|s| UtcTime::parse_field("until", s))
                .transpose()?,
        )
    }

    /// True when the range has no bound.
    pub fn is_unbounded(&self) -> bool {
        self.since.is_none() && self.until.is_none()
    }

    /// Whether `t` is in the range.
    pub fn contains(&self, t: UtcTime) -> bool {
        self.since.is_none_or(|s| t >= s) && self.until.is_none_or(|u| t < u)
    }

    /// Whether a stored RFC 3339 time is in the range (a time that does not parse, never
    /// written by this service, is in no bounded range).
    pub fn contains_text(&self, stored: &str) -> bool {
        self.is_unbounded() || UtcTime::parse_rfc3339(stored).is_some_and(|t| self.contains(t))
    }

    /// The store's filter of this range.
    pub fn store_filter(&self) -> crate::store::ReceivedRange {
        crate::store::ReceivedRange {
            since: self.since.map(UtcTime::store_key),
            until: self.until.map(UtcTime::store_key),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_and_renders_rfc3339() {
        let t = UtcTime::parse_rfc3339("2026-01-02T03:04:05.678Z").unwrap();
        assert_eq!(t.to_rfc3339(), "2026-01-02T03:04:05.678Z");
        assert_eq!(t.unix_seconds(), 1_767_323_045);
        assert_eq!(t.subsec_nanos(), 678_000_000);
        // Offsets, lower case, a space, no fraction, long fractions.
        for s in [
            "2026-01-02T05:04:05.678+02:00",
            "2026-01-01T23:34:05.678-03:30",
            "2026-01-02t03:04:05.678z",
            "2026-01-02 03:04:05.678Z",
            "2026-01-02T03:04:05.678000000999Z",
        ] {
            assert_eq!(UtcTime::parse_rfc3339(s), Some(t), "{s}");
        }
        assert_eq!(
            UtcTime::parse_rfc3339("1970-01-01T00:00:00Z"),
            UtcTime::from_unix(0, 0)
        );
        assert_eq!(
            UtcTime::parse_rfc3339("2024-02-29T00:00:00Z").map(UtcTime::to_rfc3339),
            Some("2024-02-29T00:00:00.000Z".to_owned())
        );
        for bad in [
            "",
            "yesterday",
            "2026-01-02",
            "2026-01-02T03:04:05",
            "2026-13-02T03:04:05Z",
            "2026-02-30T03:04:05Z",
            "2025-02-29T03:04:05Z",
            "2026-01-02T24:04:05Z",
            "2026-01-02T03:04:05.Z",
            "2026-01-02T03:04:05+0100",
            "2026-01-02T03:04:05 01:00",
            "+026-01-02T03:04:05Z",
            "0000-01-02T03:04:05Z",
            "2026-01-02T03:04:05ZZ",
        ] {
            assert_eq!(UtcTime::parse_rfc3339(bad), None, "{bad}");
        }
        let e = UtcTime::parse_field("since", "2026-01-02T03:04:05 01:00").unwrap_err();
        assert_eq!(e.field(), Some("since"));
        assert!(e.public_message().contains("%2B"), "{e}");
    }

    #[test]
    fn store_keys_round_up_so_text_comparison_is_exact() {
        let t = |s| UtcTime::parse_rfc3339(s).unwrap();
        assert_eq!(
            t("2026-01-02T03:04:05.6781Z").store_key(),
            "2026-01-02T03:04:05.679Z"
        );
        assert_eq!(
            t("2026-01-02T03:04:05.678Z").store_key(),
            "2026-01-02T03:04:05.678Z"
        );
        assert_eq!(
            t("2026-12-31T23:59:59.9999Z").store_key(),
            "2027-01-01T00:00:00.000Z"
        );
        // Round trips over a span of dates, before and after the epoch.
        for s in [
            -62_135_596_800i64,
            -1,
            0,
            951_782_400,
            4_102_444_800,
            253_402_300_799,
        ] {
            let u = UtcTime::from_unix(s, 5_000_000).unwrap();
            assert_eq!(UtcTime::parse_rfc3339(&u.to_rfc3339()), Some(u), "{s}");
        }
        assert_eq!(UtcTime::from_unix(253_402_300_800, 0), None);
        assert_eq!(UtcTime::from_unix(0, -1), None);
        assert_eq!(UtcTime::from_unix(0, 1_000_000_000), None);
    }

    #[test]
    fn ranges_are_inclusive_exclusive_and_checked() {
        let t = |s| UtcTime::parse_rfc3339(s).unwrap();
        let r =
            TimeRange::parse(Some("2026-01-02T00:00:00Z"), Some("2026-01-03T00:00:00Z")).unwrap();
        assert!(r.contains(t("2026-01-02T00:00:00Z")));
        assert!(r.contains_text("2026-01-02T23:59:59.999Z"));
        assert!(!r.contains_text("2026-01-03T00:00:00.000Z"));
        assert!(!r.contains_text("not a time"));
        assert!(TimeRange::default().contains_text("not a time"));
        let e = TimeRange::parse(Some("2026-01-02T00:00:00Z"), Some("2026-01-02T00:00:00Z"))
            .unwrap_err();
        assert_eq!(e.field(), Some("until"));
        let e = TimeRange::parse(Some("soon"), None).unwrap_err();
        assert_eq!(e.field(), Some("since"));
        let e = TimeRange::parse(None, Some("2026-01-02")).unwrap_err();
        assert_eq!(e.field(), Some("until"));
    }
}
