//! The cycles CSV of the CLI and of `text/csv` uploads: header `cycle,time,voltage,current,speed`,
//! one row per sample, the rows of a cycle contiguous and in time order, cycles numbered from 0.
//!
//! Pure text in, [`CycleData`] out: the sample period of each cycle is taken from its time
//! column, which must be uniformly spaced.

use crate::core::estimate::CycleData;
use std::fmt::Write as _;

/// The required header.
pub const HEADER: &str = "cycle,time,voltage,current,speed";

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

struct Building {
    cycle: u32,
    first_line: usize,
    time: Vec<f64>,
    data: CycleData,
}

impl Building {
    fn finish(self) -> Result<(u32, CycleData), CsvError> {
        let Building {
            cycle,
            first_line,
            time,
            mut data,
        } = self;
        if time.len() < 2 {
            return Err(err(
                first_line,
                format!(
                    "cycle {cycle} has one sample; at least two are needed to infer dt from the time column"
                ),
            ));
        }
        let dt = time[1] - time[0];
        if dt <= 0.0 {
            return Err(err(
                first_line,
                format!("cycle {cycle}: time must increase"),
            ));
        }
        for (k, w) in time.windows(2).enumerate() {
            if ((w[1] - w[0]) - dt).abs() > 1e-6 * dt.max(1e-12) + 1e-9 {
                return Err(err(
                    first_line + k + 1,
                    format!(
                        "cycle {cycle}: time step {} differs from the cycle's sample period {dt} (samples must be uniformly spaced)",
                        w[1] - w[0]
                    ),
                ));
            }
        }
        data.dt = dt;
        Ok((cycle, data))
    }
}

/// Parses a cycles CSV.
///
/// # Errors
/// [`CsvError`] with the line of the first problem: a wrong header, a row with the wrong
/// number of columns, a value that is not a finite number, a cycle index that is not a
/// non-negative integer, a cycle whose rows are split, or a non-uniform time column.
pub fn parse_cycles_csv(text: &str) -> Result<Vec<(u32, CycleData)>, CsvError> {
    // Spreadsheet exports start with a UTF-8 byte-order mark; it is not part of the header.
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let mut lines = text
        .lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l.trim_end_matches('\r')));
    let header = loop {
        match lines.next() {
            Some((_, l)) if l.trim().is_empty() => continue,
            Some(h) => break h,
            None => return Err(err(1, format!("empty CSV: expected the header `{HEADER}`"))),
        }
    };
    let cols: Vec<&str> = header.1.split(',').map(str::trim).collect();
    if cols != HEADER.split(',').collect::<Vec<_>>() {
        return Err(err(
            header.0,
            format!("header must be `{HEADER}`, got `{}`", header.1.trim()),
        ));
    }
    let mut out: Vec<(u32, CycleData)> = Vec::new();
    let mut seen = std::collections::HashSet::new();
    let mut current: Option<Building> = None;
    for (line, row) in lines {
        if row.trim().is_empty() {
            continue;
        }
        let fields: Vec<&str> = row.split(',').map(str::trim).collect();
        if fields.len() != 5 {
            return Err(err(
                line,
                format!("expected 5 columns ({HEADER}), got {}", fields.len()),
            ));
        }
        let cycle: u32 = fields[0].parse().map_err(|_| {
            err(
                line,
                format!("cycle must be a non-negative integer, got `{}`", fields[0]),
            )
        })?;
        let mut v = [0.0; 4];
        for (j, name) in ["time", "voltage", "current", "speed"].iter().enumerate() {
            let x: f64 = fields[j + 1].parse().map_err(|_| {
                err(
                    line,
                    format!("{name} must be a number, got `{}`", fields[j + 1]),
                )
            })?;
            if !x.is_finite() {
                return Err(err(
                    line,
                    format!("{name} must be a finite number, got `{}`", fields[j + 1]),
                ));
            }
            v[j] = x;
        }
        if current.as_ref().is_none_or(|b| b.cycle != cycle) {
            if let Some(done) = current.take() {
                out.push(done.finish()?);
            }
            if !seen.insert(cycle) {
                return Err(err(
                    line,
                    format!(
                        "cycle {cycle} appears again after other cycles; keep each cycle's rows together"
                    ),
                ));
            }
            current = Some(Building {
                cycle,
                first_line: line,
                time: Vec::new(),
                data: CycleData {
                    dt: 0.0,
                    voltage: Vec::new(),
                    current: Vec::new(),
                    speed: Vec::new(),
                },
            });
        }
        let b = current.as_mut().expect("set above");
        b.time.push(v[0]);
        b.data.voltage.push(v[1]);
        b.data.current.push(v[2]);
        b.data.speed.push(v[3]);
    }
    if let Some(done) = current.take() {
        out.push(done.finish()?);
    }
    Ok(out)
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
    }
}
