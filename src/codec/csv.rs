//! The cycles CSV of the CLI and of `text/csv` uploads: a header naming the columns `cycle`,
//! `time`, `voltage`, `current` and `speed` (in any order; other columns are ignored), one row
//! per sample, the rows of a cycle contiguous and in time order.
//!
//! Pure text in, [`CycleData`] out: the sample period of each cycle is taken from its time
//! column, which must be uniformly spaced. A UTF-8 byte-order mark before the header is
//! accepted (spreadsheet exports write one).
//!
//! The reader streams: [`read_cycles_csv`] takes any [`BufRead`] and reuses one line buffer,
//! [`parse_cycles_csv`] walks a string in place; neither allocates per line, and the numbers
//! are parsed with `fast-float2` (correctly rounded, the same values as `str::parse::<f64>`).

use crate::core::estimate::CycleData;
use std::collections::HashSet;
use std::fmt::Write as _;
use std::io::BufRead;

/// The header [`write_cycles_csv`] writes (and the columns a file must have, in any order).
pub const HEADER: &str = "cycle,time,voltage,current,speed";

/// The required columns, in [`HEADER`] order.
const COLUMNS: [&str; 5] = ["cycle", "time", "voltage", "current", "speed"];

/// A malformed CSV: the 1-based line and what is wrong there.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("line {line}: {reason}")]
pub struct CsvError {
    /// 1-based line number (1 is the header).
    pub line: usize,
    /// What is wrong.
    pub reason: String,
}

fn err(line: usize, reason: impl Into<String>) -> CsvError {
    CsvError {
        line,
        reason: reason.into(),
    }
}

/// Column role: one of [`COLUMNS`] by index, or ignored.
const IGNORED: u8 = u8::MAX;

struct Building {
    cycle: u32,
    first_line: usize,
    t0: f64,
    t_prev: f64,
    dt: f64,
    data: CycleData,
}

impl Building {
    fn new(cycle: u32, first_line: usize, capacity: usize) -> Self {
        Self {
            cycle,
            first_line,
            t0: 0.0,
            t_prev: 0.0,
            dt: 0.0,
            data: CycleData {
                dt: 0.0,
                voltage: Vec::with_capacity(capacity),
                current: Vec::with_capacity(capacity),
                speed: Vec::with_capacity(capacity),
            },
        }
    }

    /// Appends one sample; checks the time column against the cycle's sample period.
    #[inline]
    fn push(&mut self, line: usize, [t, v, i, w]: [f64; 4]) -> Result<(), CsvError> {
        let n = self.data.speed.len();
        match n {
            0 => self.t0 = t,
            1 => {
                self.dt = t - self.t0;
                if self.dt <= 0.0 {
                    return Err(err(
                        self.first_line,
                        format!("cycle {}: time must increase", self.cycle),
                    ));
                }
            }
            _ => {
                let step = t - self.t_prev;
                if (step - self.dt).abs() > 1e-6 * self.dt.max(1e-12) + 1e-9 {
                    return Err(err(
                        line,
                        format!(
                            "cycle {}: time step {step} differs from the cycle's sample period {} (samples must be uniformly spaced)",
                            self.cycle, self.dt
                        ),
                    ));
                }
            }
        }
        self.t_prev = t;
        self.data.voltage.push(v);
        self.data.current.push(i);
        self.data.speed.push(w);
        Ok(())
    }

    fn finish(self) -> Result<(u32, CycleData), CsvError> {
        let Building {
            cycle,
            first_line,
            dt,
            mut data,
            ..
        } = self;
        if data.speed.len() < 2 {
            return Err(err(
                first_line,
                format!(
                    "cycle {cycle} has one sample; at least two are needed to infer dt from the time column"
                ),
            ));
        }
        data.dt = dt;
        Ok((cycle, data))
    }
}

/// The state of one parse, fed line by line.
struct Parser {
    /// Lines seen so far (the number of the line being parsed).
    line: usize,
    /// Role of each column, `None` until the header is read.
    roles: Option<Vec<u8>>,
    /// The header as written, for messages.
    header: String,
    out: Vec<(u32, CycleData)>,
    seen: HashSet<u32>,
    current: Option<Building>,
}

#[inline]
fn trim(mut s: &[u8]) -> &[u8] {
    while let [first, rest @ ..] = s {
        if first.is_ascii_whitespace() {
            s = rest;
        } else {
            break;
        }
    }
    while let [rest @ .., last] = s {
        if last.is_ascii_whitespace() {
            s = rest;
        } else {
            break;
        }
    }
    s
}

/// A non-negative integer that fits in u32 (digits only, an optional leading `+`).
#[inline]
fn parse_u32(s: &[u8]) -> Option<u32> {
    let digits = s.strip_prefix(b"+").unwrap_or(s);
    if digits.is_empty() {
        return None;
    }
    let mut v: u32 = 0;
    for &b in digits {
        if !b.is_ascii_digit() {
            return None;
        }
        v = v.checked_mul(10)?.checked_add(u32::from(b - b'0'))?;
    }
    Some(v)
}

fn lossy(s: &[u8]) -> std::borrow::Cow<'_, str> {
    String::from_utf8_lossy(s)
}

impl Parser {
    fn new() -> Self {
        Self {
            line: 0,
            roles: None,
            header: String::new(),
            out: Vec::new(),
            seen: HashSet::new(),
            current: None,
        }
    }

    fn header(&mut self, row: &[u8]) -> Result<(), CsvError> {
        let row = row.strip_prefix("\u{feff}".as_bytes()).unwrap_or(row);
        let text = lossy(trim(row)).into_owned();
        let mut roles = Vec::new();
        let mut found = [false; 5];
        for name in text.split(',').map(str::trim) {
            let role = match COLUMNS.iter().position(|c| *c == name) {
                Some(j) if found[j] => {
                    return Err(err(
                        self.line,
                        format!("the header names the column `{name}` twice: `{text}`"),
                    ));
                }
                Some(j) => {
                    found[j] = true;
                    j as u8
                }
                None => IGNORED,
            };
            roles.push(role);
        }
        let missing: Vec<&str> = COLUMNS
            .iter()
            .zip(found)
            .filter(|(_, f)| !f)
            .map(|(c, _)| *c)
            .collect();
        if !missing.is_empty() {
            return Err(err(
                self.line,
                format!(
                    "the header lacks the column{} `{}` (it needs {HEADER}, in any order), got `{text}`",
                    if missing.len() > 1 { "s" } else { "" },
                    missing.join("`, `"),
                ),
            ));
        }
        self.roles = Some(roles);
        self.header = text;
        Ok(())
    }

    /// Feeds one line (without its `\n`; a trailing `\r` is allowed).
    #[inline]
    fn feed(&mut self, raw: &[u8]) -> Result<(), CsvError> {
        self.line += 1;
        let row = raw.strip_suffix(b"\r").unwrap_or(raw);
        let Some(roles) = &self.roles else {
            let bare = row.strip_prefix("\u{feff}".as_bytes()).unwrap_or(row);
            if trim(bare).is_empty() {
                return Ok(());
            }
            return self.header(row);
        };
        if trim(row).is_empty() {
            return Ok(());
        }
        let line = self.line;
        let mut fields: [&[u8]; 5] = [&[]; 5];
        let mut count = 0;
        for field in row.split(|b| *b == b',') {
            if let Some(&role) = roles.get(count)
                && role != IGNORED
            {
                fields[role as usize] = trim(field);
            }
            count += 1;
        }
        if count != roles.len() {
            return Err(err(
                line,
                format!(
                    "expected {} columns ({}), got {count}",
                    roles.len(),
                    self.header
                ),
            ));
        }
        let cycle = parse_u32(fields[0]).ok_or_else(|| {
            err(
                line,
                format!(
                    "cycle must be a non-negative integer, got `{}`",
                    lossy(fields[0])
                ),
            )
        })?;
        let mut v = [0.0; 4];
        for j in 0..4 {
            let text = fields[j + 1];
            let x: f64 = fast_float2::parse(text).map_err(|_| {
                err(
                    line,
                    format!("{} must be a number, got `{}`", COLUMNS[j + 1], lossy(text)),
                )
            })?;
            if !x.is_finite() {
                return Err(err(
                    line,
                    format!(
                        "{} must be a finite number, got `{}`",
                        COLUMNS[j + 1],
                        lossy(text)
                    ),
                ));
            }
            v[j] = x;
        }
        if self.current.as_ref().is_none_or(|b| b.cycle != cycle) {
            let mut capacity = 0;
            if let Some(done) = self.current.take() {
                capacity = done.data.speed.len();
                self.out.push(done.finish()?);
            }
            if !self.seen.insert(cycle) {
                return Err(err(
                    line,
                    format!(
                        "cycle {cycle} appears again after other cycles; keep each cycle's rows together"
                    ),
                ));
            }
            self.current = Some(Building::new(cycle, line, capacity));
        }
        self.current.as_mut().expect("set above").push(line, v)
    }

    fn finish(mut self) -> Result<Vec<(u32, CycleData)>, CsvError> {
        if self.roles.is_none() {
            return Err(err(
                self.line.max(1),
                format!("empty CSV: expected a header such as `{HEADER}`"),
            ));
        }
        if let Some(done) = self.current.take() {
            self.out.push(done.finish()?);
        }
        Ok(self.out)
    }
}

/// Parses a cycles CSV held in memory.
///
/// # Errors
/// [`CsvError`] with the line of the first problem: a header without one of the columns, a
/// row with a different number of columns than the header, a value that is not a finite
/// number, a cycle index that is not a non-negative integer, a cycle whose rows are split, or
/// a non-uniform time column.
pub fn parse_cycles_csv(text: &str) -> Result<Vec<(u32, CycleData)>, CsvError> {
    let mut p = Parser::new();
    let bytes = text.as_bytes();
    let bytes = bytes.strip_suffix(b"\n").unwrap_or(bytes);
    if !bytes.is_empty() {
        for line in bytes.split(|b| *b == b'\n') {
            p.feed(line)?;
        }
    }
    p.finish()
}

/// Parses a cycles CSV from a reader, one reused line buffer (wrap a file in a
/// [`std::io::BufReader`]).
///
/// # Errors
/// As [`parse_cycles_csv`]; a read error is reported at the line being read.
pub fn read_cycles_csv(mut reader: impl BufRead) -> Result<Vec<(u32, CycleData)>, CsvError> {
    let mut p = Parser::new();
    let mut buf = Vec::with_capacity(256);
    loop {
        buf.clear();
        let n = reader
            .read_until(b'\n', &mut buf)
            .map_err(|e| err(p.line + 1, format!("reading: {e}")))?;
        if n == 0 {
            break;
        }
        let line = buf.strip_suffix(b"\n").unwrap_or(&buf);
        p.feed(line)?;
    }
    p.finish()
}

/// Writes cycles as CSV (with header). Floats use the shortest representation that parses back
/// to the same value, so a written file round-trips exactly.
pub fn write_cycles_csv<'a>(cycles: impl IntoIterator<Item = (u32, &'a CycleData)>) -> String {
    let mut s = String::from(HEADER);
    s.push('\n');
    for (cycle, d) in cycles {
        for k in 0..d.speed.len() {
            let t = k as f64 * d.dt;
            let _ = writeln!(
                s,
                "{cycle},{t},{},{},{}",
                d.voltage[k], d.current[k], d.speed[k]
            );
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip() {
        // Values without a short decimal form (0.1 + 0.2, 1/3, a subnormal, −0.0, large
        // magnitudes) check that the writer's shortest representation parses back bit for bit.
        let d = CycleData {
            dt: 0.005,
            voltage: vec![10.0, 10.0, 0.0, -24.0],
            current: vec![0.0, 0.1 + 0.2, 1.0 / 3.0, -0.0],
            speed: vec![0.0, -0.01, 5e-324, 1.234_567_890_123_456_7e300],
        };
        let e = CycleData {
            dt: 1.0 / 3.0,
            voltage: vec![24.0, 24.0, 24.0],
            current: vec![0.7, 0.69, 0.68],
            speed: vec![3.0, 30.0, 300.0],
        };
        let text = write_cycles_csv([(0, &d), (7, &e)]);
        let back = parse_cycles_csv(&text).unwrap();
        assert_eq!(back, vec![(0, d.clone()), (7, e)]);
        // Every channel bit for bit (assert_eq! on f64 treats 0.0 and −0.0 as equal).
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&back[0].1.current), bits(&d.current));
        assert_eq!(bits(&back[0].1.speed), bits(&d.speed));
        assert_eq!(back[0].1.dt.to_bits(), d.dt.to_bits());
        assert_eq!(read_cycles_csv(text.as_bytes()).unwrap(), back);
    }

    #[test]
    fn errors_name_the_line() {
        assert_eq!(
            parse_cycles_csv("cycle,t,voltage,current,speed\n")
                .unwrap_err()
                .line,
            1
        );
        let e =
            parse_cycles_csv("cycle,time,voltage,current,speed\n0,0,10,0,0\n0,0.005,10,abc,0\n")
                .unwrap_err();
        assert_eq!(e.line, 3);
        assert!(e.reason.contains("current"));
        let e = parse_cycles_csv("cycle,time,voltage,current,speed\n0,0,10,0,0\n0,0.005,10,0\n")
            .unwrap_err();
        assert_eq!(e.line, 3);
        let e = parse_cycles_csv("cycle,time,voltage,current,speed\n0,0,1,0,0\n0,0.1,1,0,0\n1,0,1,0,0\n1,0.1,1,0,0\n0,0.2,1,0,0\n").unwrap_err();
        assert_eq!(e.line, 6);
        let e = parse_cycles_csv("cycle,time,voltage,current,speed\n0,0,1,0,NaN\n").unwrap_err();
        assert_eq!(e.line, 2);
        let e = parse_cycles_csv(
            "cycle,time,voltage,current,speed\n0,0,1,0,0\n0,0.1,1,0,0\n0,0.3,1,0,0\n",
        )
        .unwrap_err();
        assert_eq!(e.line, 4);
        let e = parse_cycles_csv("cycle,time,voltage,current,speed\n0,0,1,0,0\n1,0,1,0,0\n")
            .unwrap_err();
        assert_eq!(e.line, 2);
        assert!(e.reason.contains("one sample"), "{}", e.reason);
        let e = parse_cycles_csv("cycle,time,voltage,current,speed\n-1,0,1,0,0\n").unwrap_err();
        assert_eq!(e.line, 2);
        assert!(e.reason.contains("cycle"), "{}", e.reason);
        let e = parse_cycles_csv("").unwrap_err();
        assert_eq!(e.line, 1);
        assert!(e.reason.contains("empty"), "{}", e.reason);
        // The reader reports the same lines.
        let e = read_cycles_csv(
            "cycle,time,voltage,current,speed\n0,0,10,0,0\n0,0.005,10,abc,0\n".as_bytes(),
        )
        .unwrap_err();
        assert_eq!(e.line, 3);
    }

    #[test]
    fn columns_in_any_order_extra_ignored_missing_named() {
        let canonical = "cycle,time,voltage,current,speed\n\
                         0,0,10,0,0\n0,0.005,10,0.41,0.01\n0,0.01,10,0.62,0.05\n";
        let want = parse_cycles_csv(canonical).unwrap();
        let shuffled = "speed, note ,current,cycle,voltage,time\n\
                        0,a,0,0,10,0\n0.01,b,0.41,0,10,0.005\n0.05,,0.62,0,10,0.01\n";
        assert_eq!(parse_cycles_csv(shuffled).unwrap(), want);
        let e = parse_cycles_csv("time,voltage,cycle,current\n0,1,0,0\n").unwrap_err();
        assert_eq!(e.line, 1);
        assert!(
            e.reason.contains("lacks the column `speed`"),
            "{}",
            e.reason
        );
        let e = parse_cycles_csv("time,voltage,cycle\n").unwrap_err();
        assert!(e.reason.contains("`current`, `speed`"), "{}", e.reason);
        let e = parse_cycles_csv("cycle,time,voltage,current,speed,speed\n").unwrap_err();
        assert!(e.reason.contains("twice"), "{}", e.reason);
        // A row must have the header's number of columns, extra ones included.
        let e = parse_cycles_csv("cycle,time,voltage,current,speed,x\n0,0,1,0,0\n").unwrap_err();
        assert_eq!(e.line, 2);
        assert!(e.reason.contains("expected 6 columns"), "{}", e.reason);
    }

    #[test]
    fn byte_order_mark_crlf_and_blank_lines_are_accepted() {
        let text = "\u{feff}cycle,time,voltage,current,speed\r\n0,0,10,0,0\r\n\r\n0,0.005,10,0.41,0.01\r\n";
        let c = parse_cycles_csv(text).unwrap();
        assert_eq!(c.len(), 1);
        assert_eq!(c[0].1.current, vec![0.0, 0.41]);
        assert_eq!(read_cycles_csv(text.as_bytes()).unwrap(), c);
        // Lines are still counted from the BOM line.
        let e =
            parse_cycles_csv("\u{feff}cycle,time,voltage,current,speed\n0,0,10,x,0\n").unwrap_err();
        assert_eq!(e.line, 2);
    }

    #[test]
    fn numbers_parse_exactly_as_the_standard_library_does() {
        let values = [
            "0.1",
            "-0.30000000000000004",
            "1e-300",
            "2.2250738585072014e-308",
            "123456789.123456789",
            "7.3227",
            "+5",
            ".5",
            "5.",
            "1E5",
        ];
        let mut text = String::from("cycle,time,voltage,current,speed\n");
        for (k, v) in values.iter().enumerate() {
            let _ = writeln!(text, "0,{},{v},{v},{v}", k as f64 * 0.5);
        }
        let c = parse_cycles_csv(&text).unwrap();
        for (k, v) in values.iter().enumerate() {
            let want: f64 = v.parse().unwrap();
            assert_eq!(c[0].1.voltage[k].to_bits(), want.to_bits(), "{v}");
        }
        let e = parse_cycles_csv("cycle,time,voltage,current,speed\n0,0,1,inf,0\n").unwrap_err();
        assert!(e.reason.contains("finite"), "{}", e.reason);
        let e = parse_cycles_csv("cycle,time,voltage,current,speed\n0,0,1,1.0.0,0\n").unwrap_err();
        assert!(e.reason.contains("must be a number"), "{}", e.reason);
    }
}
