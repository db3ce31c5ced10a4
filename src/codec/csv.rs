//! The cycles CSV of the CLI and of `text/csv` uploads: a header naming the columns `cycle`,
//! `time`, `voltage`, `current` and `speed` (in any order; other columns are ignored), one row
//! per sample, the rows of a cycle contiguous and in time order.
//!
//! Pure text in, [`CycleData`] out: the sample period of each cycle is taken from its time
//! column, which must be uniformly spaced. A UTF-8 byte-order mark before the header is
//! accepted (spreadsheet exports write one).
//!
//! The reader streams: [`read_cycles_csv`] takes any [`Read`] and reuses one buffer,
//! [`parse_cycles_csv`] (and [`parse_cycles_bytes`]) walks the text in place, and
//! [`map_cycles_csv_parallel`] reads segments on all cores; none allocates per line, and the
//! numbers are parsed with `fast-float2` (correctly rounded, the same values as
//! `str::parse::<f64>`). In place, a plainly written row (no
//! padding, whole numbers) is read in one pass, each number parsed where it starts and the
//! separators checked after it; any other row goes to the general line reader, which gives the
//! same values or names the error, so the fast path changes no result
//! ([`parse_cycles_bytes_general`] is the reference it is tested against).

use crate::core::estimate::CycleData;
use std::collections::HashSet;
use std::fmt::Write as _;
use std::io::Read;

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
    /// A new cycle, in `spare`'s buffers if there is one.
    fn new(cycle: u32, first_line: usize, capacity: usize, spare: Option<CycleData>) -> Self {
        let data = match spare {
            Some(mut d) => {
                d.voltage.clear();
                d.current.clear();
                d.speed.clear();
                d
            }
            None => CycleData {
                dt: 0.0,
                voltage: Vec::with_capacity(capacity),
                current: Vec::with_capacity(capacity),
                speed: Vec::with_capacity(capacity),
            },
        };
        Self {
            cycle,
            first_line,
            t0: 0.0,
            t_prev: 0.0,
            dt: 0.0,
            data,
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
    /// Buffers of cycles done with, for the next cycles (see [`map_cycles_csv_parallel`]).
    spare: Vec<CycleData>,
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
            spare: Vec::new(),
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
        self.sample(line, cycle, v)
    }

    /// The fast path of [`Parser::feed_all`]: one plainly written row at the start of `text`
    /// (every field unpadded, each number whole as `fast_float2` reads it, the cycle plain
    /// digits within u32), read in one pass without splitting it first. Returns the row's values and its
    /// length with its line end (`\n` or `\r\n`, or none at the end of the text), or `None`
    /// for anything else, which [`Parser::feed`] then reads (the same values, or the error).
    #[inline]
    fn plain_row(roles: &[u8], text: &[u8]) -> Option<(u32, [f64; 4], usize)> {
        let mut pos = 0;
        let mut cycle = None;
        let mut v = [0.0; 4];
        for (k, &role) in roles.iter().enumerate() {
            let rest = &text[pos..];
            let n = match role {
                0 => {
                    let n = rest.iter().take_while(|b| b.is_ascii_digit()).count();
                    // Plain digits only (no sign); beyond u32 goes to the general path.
                    cycle = Some(parse_u32(&rest[..n])?);
                    n
                }
                IGNORED => rest
                    .iter()
                    .position(|&b| b == b',' || b == b'\n' || b == b'\r')
                    .unwrap_or(rest.len()),
                r => {
                    let (x, n) = fast_float2::parse_partial::<f64, _>(rest).ok()?;
                    if !x.is_finite() {
                        return None;
                    }
                    v[usize::from(r) - 1] = x;
                    n
                }
            };
            pos += n;
            if k + 1 < roles.len() {
                if text.get(pos) != Some(&b',') {
                    return None;
                }
                pos += 1;
            }
        }
        let end = match &text[pos..] {
            [] => 0,
            [b'\n', ..] | [b'\r'] => 1,
            [b'\r', b'\n', ..] => 2,
            _ => return None,
        };
        Some((cycle?, v, pos + end))
    }

    /// Feeds the lines of `text` that end with `\n` (plainly written rows through
    /// [`Parser::plain_row`] unless `general_only`) and returns how many bytes that was: all of
    /// `text` up to and including its last `\n`.
    fn feed_lines(&mut self, text: &[u8], general_only: bool) -> Result<usize, CsvError> {
        let Some(last) = text.iter().rposition(|&b| b == b'\n') else {
            return Ok(0);
        };
        let text = &text[..=last];
        let mut pos = 0;
        while pos < text.len() {
            let plain = match (&self.roles, general_only) {
                (Some(roles), false) => Self::plain_row(roles, &text[pos..]),
                _ => None,
            };
            if let Some((cycle, v, n)) = plain {
                // A plain row here always ends with its line end (the text does).
                self.line += 1;
                self.sample(self.line, cycle, v)?;
                pos += n;
                continue;
            }
            let n = text[pos..]
                .iter()
                .position(|&b| b == b'\n')
                .expect("the text ends with a line end");
            self.feed(&text[pos..pos + n])?;
            pos += n + 1;
        }
        Ok(text.len())
    }

    /// Feeds every line of `text`, the last one with or without its `\n`.
    fn feed_all(&mut self, text: &[u8], general_only: bool) -> Result<(), CsvError> {
        let n = self.feed_lines(text, general_only)?;
        if n < text.len() {
            self.feed(&text[n..])?;
        }
        Ok(())
    }

    /// Appends one sample of `cycle`, read at `line`, closing the previous cycle if it was
    /// another one.
    #[inline]
    fn sample(&mut self, line: usize, cycle: u32, v: [f64; 4]) -> Result<(), CsvError> {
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
            self.current = Some(Building::new(cycle, line, capacity, self.spare.pop()));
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
    parse_cycles_bytes(text.as_bytes())
}

/// [`parse_cycles_csv`] on bytes (a file read whole; text that is not UTF-8 is named lossily in
/// messages, and is never a number).
///
/// # Errors
/// As [`parse_cycles_csv`].
pub fn parse_cycles_bytes(text: &[u8]) -> Result<Vec<(u32, CycleData)>, CsvError> {
    let mut p = Parser::new();
    p.feed_all(text, false)?;
    p.finish()
}

/// The cycle of a row, if its cycle field is unpadded (where to cut, not a parse: the segment's
/// reader reads the row again).
fn row_cycle(roles: &[u8], line: &[u8]) -> Option<u32> {
    let column = roles.iter().position(|&r| r == 0)?;
    parse_u32(line.split(|&b| b == b',').nth(column)?)
}

/// Where `text` (whole rows from a cycle's first) can be cut before a change of cycle: the
/// start of the last complete line's cycle run, or `None` if every complete line is of one
/// cycle (or a line on the way is not plainly written).
fn cycle_cut(roles: &[u8], text: &[u8]) -> Option<usize> {
    let end = text.iter().rposition(|&b| b == b'\n')?;
    let line_start = |at: usize| {
        text[..at]
            .iter()
            .rposition(|&b| b == b'\n')
            .map_or(0, |i| i + 1)
    };
    let mut start = line_start(end);
    let last = row_cycle(roles, &text[start..end])?;
    while start > 0 {
        let before = line_start(start - 1);
        if row_cycle(roles, &text[before..start - 1])? != last {
            return Some(start);
        }
        start = before;
    }
    None
}

/// Reads until `buf` holds at least `upto` bytes or the reader ends (then `true`).
fn fill(reader: &mut impl Read, buf: &mut Vec<u8>, upto: usize) -> std::io::Result<bool> {
    while buf.len() < upto {
        let want = (upto - buf.len()) as u64;
        if reader.by_ref().take(want).read_to_end(buf)? == 0 {
            return Ok(true);
        }
    }
    Ok(false)
}

/// Reads a cycles CSV and maps every cycle through `f` on all cores, in file order: the CLI's
/// `estimate`, which needs each cycle's samples only until its estimate is computed. `f` maps a
/// run of consecutive cycles (one segment's) and answers one value per cycle, in order, so that
/// it can estimate them together ([`crate::core::estimate::estimate_cycles`]).
///
/// The text is read in segments of about [`SEGMENT`] bytes, each cut where the cycle changes;
/// each segment is parsed by a worker thread (one per core) with its own reader, its cycles
/// mapped through `f` as soon as it is parsed and its memory then reused, so that neither the
/// text nor the samples are ever held whole (fresh memory costs a page fault per 4 KiB). The
/// result is `None` wherever it could differ from [`read_cycles_csv`]'s: a segment that fails
/// to parse, a cycle found in two segments, a header that does not parse. The caller then reads
/// the text again with the one reader, for its error.
///
/// # Errors
/// Read errors.
pub fn map_cycles_csv_parallel<T: Send>(
    reader: impl Read,
    f: impl Fn(&[(u32, CycleData)]) -> Vec<T> + Sync,
) -> std::io::Result<Option<Vec<(u32, T)>>> {
    map_segments(reader, f, SEGMENT)
}

/// [`map_cycles_csv_parallel`] with segments of about `segment` bytes.
fn map_segments<T: Send>(
    mut reader: impl Read,
    f: impl Fn(&[(u32, CycleData)]) -> Vec<T> + Sync,
    segment: usize,
) -> std::io::Result<Option<Vec<(u32, T)>>> {
    use std::sync::{Mutex, mpsc};
    let workers = std::thread::available_parallelism()
        .map_or(1, |n| n.get())
        .min(8);
    // The header, from the first lines.
    let mut head = Parser::new();
    let mut cur = Vec::with_capacity(segment + segment / 2);
    let mut eof = false;
    let mut fed = 0;
    while head.roles.is_none() {
        if eof {
            return Ok(None);
        }
        eof = fill(&mut reader, &mut cur, fed + segment)?;
        while head.roles.is_none() {
            let Some(n) = cur[fed..].iter().position(|&b| b == b'\n') else {
                break;
            };
            if head.feed(&cur[fed..fed + n]).is_err() {
                return Ok(None);
            }
            fed += n + 1;
        }
    }
    cur.drain(..fed);
    let roles = head.roles.clone().expect("read above");
    let header = head.header.clone();
    let (job_tx, job_rx) = mpsc::sync_channel::<(usize, Vec<u8>)>(workers);
    let job_rx = Mutex::new(job_rx);
    let (free_tx, free_rx) = mpsc::channel::<Vec<u8>>();
    let (done_tx, done_rx) = mpsc::channel::<(usize, Option<Vec<(u32, T)>>)>();
    std::thread::scope(|scope| -> std::io::Result<Option<Vec<(u32, T)>>> {
        for _ in 0..workers {
            let (job_rx, free_tx, done_tx) = (&job_rx, free_tx.clone(), done_tx.clone());
            let (roles, header, f) = (&roles, &header, &f);
            scope.spawn(move || {
                // The samples of the cycles done with, for the next segment's.
                let mut spare = Vec::new();
                loop {
                    // A worker that panicked (in `f`) poisons the lock; the others go on, and
                    // the scope re-raises the panic once they are done.
                    let job = job_rx
                        .lock()
                        .unwrap_or_else(std::sync::PoisonError::into_inner)
                        .recv();
                    let Ok((k, text)) = job else {
                        break;
                    };
                    let mut p = Parser::new();
                    p.roles = Some(roles.clone());
                    p.header = header.clone();
                    p.spare = std::mem::take(&mut spare);
                    let out =
                        p.feed_all(&text, false)
                            .and_then(|()| p.finish())
                            .ok()
                            .map(|cycles| {
                                let answers = f(&cycles);
                                assert_eq!(answers.len(), cycles.len(), "one answer per cycle");
                                let out = cycles.iter().map(|(c, _)| *c).zip(answers).collect();
                                spare.extend(cycles.into_iter().map(|(_, d)| d));
                                out
                            });
                    let _ = free_tx.send(text);
                    if done_tx.send((k, out)).is_err() {
                        break;
                    }
                }
            });
        }
        drop(done_tx);
        // At most this many segment buffers exist; the reader waits for a free one.
        let mut buffers = 1;
        let mut next_buffer = || {
            if let Ok(mut b) = free_rx.try_recv() {
                b.clear();
                return b;
            }
            if buffers < workers + 2 {
                buffers += 1;
                return Vec::with_capacity(segment + segment / 2);
            }
            let mut b = free_rx.recv().expect("a worker returns each buffer");
            b.clear();
            b
        };
        let mut segments = 0;
        let mut want = segment;
        loop {
            if !eof {
                eof = fill(&mut reader, &mut cur, want)?;
            }
            if eof {
                if !cur.is_empty() {
                    job_tx.send((segments, cur)).expect("the workers run");
                    segments += 1;
                }
                break;
            }
            match cycle_cut(&roles, &cur) {
                Some(cut) => {
                    let mut next = next_buffer();
                    next.extend_from_slice(&cur[cut..]);
                    cur.truncate(cut);
                    job_tx.send((segments, cur)).expect("the workers run");
                    segments += 1;
                    cur = next;
                    want = segment;
                }
                // One cycle so far: read on until it ends.
                None => want = cur.len() + segment,
            }
        }
        drop(job_tx);
        let mut parts: Vec<Option<Vec<(u32, T)>>> = (0..segments).map(|_| None).collect();
        for (k, out) in done_rx.iter() {
            match out {
                Some(out) => parts[k] = Some(out),
                None => return Ok(None),
            }
        }
        let mut seen = HashSet::new();
        let mut all = Vec::new();
        for part in parts {
            let Some(part) = part else {
                return Ok(None);
            };
            for (c, t) in part {
                if !seen.insert(c) {
                    return Ok(None);
                }
                all.push((c, t));
            }
        }
        Ok(Some(all))
    })
}

/// Bytes per segment of [`map_cycles_csv_parallel`] (about 5 cycles of 500 samples).
const SEGMENT: usize = 1 << 17;

/// [`parse_cycles_bytes`] through the general line reader only (no fast path): the reference
/// the fast path is checked against, here and by the `cycles_csv` fuzz target.
///
/// # Errors
/// As [`parse_cycles_csv`].
#[doc(hidden)]
pub fn parse_cycles_bytes_general(text: &[u8]) -> Result<Vec<(u32, CycleData)>, CsvError> {
    let mut p = Parser::new();
    p.feed_all(text, true)?;
    p.finish()
}

/// Parses a cycles CSV from a reader, through one reused buffer of whole lines (a file needs no
/// [`std::io::BufReader`]).
///
/// # Errors
/// As [`parse_cycles_csv`]; a read error is reported at the line being read.
pub fn read_cycles_csv(mut reader: impl Read) -> Result<Vec<(u32, CycleData)>, CsvError> {
    let mut p = Parser::new();
    let mut buf = vec![0; 1 << 16];
    let mut filled = 0;
    loop {
        if filled == buf.len() {
            // A line longer than the buffer.
            buf.resize(buf.len() * 2, 0);
        }
        let n = loop {
            match reader.read(&mut buf[filled..]) {
                Ok(n) => break n,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) => return Err(err(p.line + 1, format!("reading: {e}"))),
            }
        };
        if n == 0 {
            break;
        }
        filled += n;
        let fed = p.feed_lines(&buf[..filled], false)?;
        buf.copy_within(fed..filled, 0);
        filled -= fed;
    }
    if filled > 0 {
        p.feed(&buf[..filled])?;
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

    /// The fast path (plainly written rows read in one pass) gives exactly what the general
    /// line reader gives, values bit for bit and errors with their lines and messages, over
    /// random files mixing plain rows with every kind of irregular one.
    #[test]
    fn the_fast_path_reads_what_the_general_reader_reads() {
        let mut seed = 0x9e37_79b9_7f4a_7c15u64;
        let mut next = |n: u64| {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            seed % n
        };
        let odd = [
            " 1.5", "1.5 ", "+2", ".5", "5.", "1E5", "-0", "-0.0", "1e-310", "inf", "NaN", "abc",
            "", "1.0.0", "1e", "0x10", "1_0", "\u{e9}",
        ];
        let (mut plain, mut errors) = (0, 0);
        for case in 0..400 {
            let shuffled = case % 3 == 1;
            let eol = if case % 5 == 0 { "\r\n" } else { "\n" };
            let mut t = String::new();
            if case % 7 == 0 {
                t.push('\u{feff}');
            }
            t.push_str(if shuffled {
                "speed,note,current,cycle,voltage,time"
            } else {
                HEADER
            });
            t.push_str(eol);
            let rows = 1 + next(40);
            let mut cycle = next(3) as u32;
            let mut k = 0;
            for _ in 0..rows {
                if next(10) == 0 {
                    cycle += 1;
                    k = 0;
                }
                let time = k as f64 * 0.005;
                k += 1;
                let num = |next: &mut dyn FnMut(u64) -> u64, t: &mut String| {
                    let x = (next(2_000_001) as f64 - 1e6) * 10f64.powi(next(12) as i32 - 8);
                    match next(60) {
                        0 => t.push_str(odd[next(odd.len() as u64) as usize]),
                        1 => t.push_str(&format!("{x:e}")),
                        2 => t.push_str(&format!("{x:.3}")),
                        _ => t.push_str(&format!("{x}")),
                    }
                };
                let cycle_text = match next(80) {
                    0 => format!("+{cycle}"),
                    1 => format!("00{cycle}"),
                    2 => "4294967296".to_owned(),
                    3 => "1234567890".to_owned(),
                    4 => format!(" {cycle}"),
                    _ => cycle.to_string(),
                };
                let time_text = if next(50) == 0 {
                    format!("{}", time + 0.001)
                } else {
                    format!("{time}")
                };
                if shuffled {
                    num(&mut next, &mut t);
                    t.push_str(if next(20) == 0 { ",x y," } else { ",n," });
                    num(&mut next, &mut t);
                    t.push(',');
                    t.push_str(&cycle_text);
                    t.push(',');
                    num(&mut next, &mut t);
                    t.push(',');
                    t.push_str(&time_text);
                } else {
                    t.push_str(&cycle_text);
                    t.push(',');
                    t.push_str(&time_text);
                    for _ in 0..3 {
                        t.push(',');
                        num(&mut next, &mut t);
                    }
                }
                match next(100) {
                    0 => t.push_str(",9"),
                    1 => t.push('\r'),
                    2 => t.push_str(eol),
                    _ => {}
                }
                t.push_str(eol);
            }
            if next(2) == 0 {
                t.truncate(t.len() - eol.len());
            }
            let fast = parse_cycles_bytes(t.as_bytes());
            let general = parse_cycles_bytes_general(t.as_bytes());
            assert_eq!(format!("{fast:?}"), format!("{general:?}"), "{t:?}");
            if fast.is_ok() {
                plain += 1
            } else {
                errors += 1
            }
        }
        // Both outcomes are exercised.
        assert!(
            plain > 50 && errors > 50,
            "{plain} parsed, {errors} refused"
        );
    }

    /// A reader that hands out at most `step` bytes per read.
    struct Trickle<'a> {
        text: &'a [u8],
        step: usize,
    }

    impl Read for Trickle<'_> {
        fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
            let n = self.step.min(buf.len()).min(self.text.len());
            buf[..n].copy_from_slice(&self.text[..n]);
            self.text = &self.text[n..];
            Ok(n)
        }
    }

    /// The segmented parse on all cores gives the one reader's cycles, in order, whatever the
    /// segment size and however the reader hands out the bytes; and where it would not (a bad
    /// row or a repeated cycle in any segment, a cycle longer than a segment) it says so
    /// instead of answering.
    #[test]
    fn the_parallel_map_reads_what_the_one_reader_reads() {
        let cycles: Vec<(u32, CycleData)> = (0..30)
            .map(|c| {
                let n = 20 + c as usize * 7;
                let d = CycleData {
                    dt: 0.005,
                    voltage: (0..n).map(|k| 24.0 - k as f64 / 7.0).collect(),
                    current: (0..n).map(|k| (k as f64 * 0.37).sin()).collect(),
                    speed: (0..n).map(|k| k as f64 * 1e-3 / 3.0).collect(),
                };
                (c * 2 + 1, d)
            })
            .collect();
        let text = write_cycles_csv(cycles.iter().map(|(c, d)| (*c, d)));
        let copy = |cycles: &[(u32, CycleData)]| -> Vec<CycleData> {
            cycles.iter().map(|(_, d)| d.clone()).collect()
        };
        for segment in [64, 1000, 4096, 1 << 19] {
            for step in [7, 4096, usize::MAX] {
                let r = Trickle {
                    text: text.as_bytes(),
                    step,
                };
                let got = map_segments(r, copy, segment).unwrap().unwrap();
                assert_eq!(
                    format!("{got:?}"),
                    format!("{cycles:?}"),
                    "{segment} {step}"
                );
            }
        }
        // The same with CRLF line ends and no final line end.
        let crlf = text.trim_end().replace('\n', "\r\n");
        let got = map_segments(crlf.as_bytes(), copy, 1000).unwrap().unwrap();
        assert_eq!(format!("{got:?}"), format!("{cycles:?}"));
        let lines: Vec<&str> = text.lines().collect();
        for at in [1, 3, lines.len() / 3, lines.len() / 2 + 5, lines.len() - 1] {
            let mut bad = lines.clone();
            bad[at] = "5,0,1,x,0";
            let bad = bad.join("\n");
            assert!(parse_cycles_bytes_general(bad.as_bytes()).is_err());
            assert!(
                map_segments(bad.as_bytes(), copy, 1000).unwrap().is_none(),
                "{at}"
            );
            let mut again = lines.clone();
            let first = again[1].to_owned();
            again.insert(at + 1, &first);
            let again = again.join("\n");
            assert!(parse_cycles_bytes_general(again.as_bytes()).is_err());
            assert!(
                map_segments(again.as_bytes(), copy, 1000)
                    .unwrap()
                    .is_none(),
                "{at}"
            );
        }
        assert!(
            map_segments("cycle,time\n".as_bytes(), copy, 1000)
                .unwrap()
                .is_none()
        );
        assert!(map_segments("".as_bytes(), copy, 1000).unwrap().is_none());
        // The one reader reads the same through any reader.
        let r = Trickle {
            text: text.as_bytes(),
            step: 7,
        };
        assert_eq!(read_cycles_csv(r).unwrap(), cycles);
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
