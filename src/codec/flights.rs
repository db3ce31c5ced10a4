//! The hover-flight CSV (one cycle of a vehicle is one flight), shared by the CLI's
//! `vehicle-*` commands and the service's flight uploads.
//!
//! Header `flight,time,altitude,roll,pitch,yaw,altitude_rate,roll_rate,pitch_rate,yaw_rate,v1,v2,v3,v4`,
//! one row per sample, the rows of a flight contiguous and in time order; dt is taken from
//! the (uniform) time column.

use crate::codec::csv::CsvError;
use crate::core::vehicle::HoverFlight;
use std::fmt::Write as _;

/// The required header.
pub const HEADER: &str =
    "flight,time,altitude,roll,pitch,yaw,altitude_rate,roll_rate,pitch_rate,yaw_rate,v1,v2,v3,v4";

fn err(line: usize, reason: impl Into<String>) -> CsvError {
    CsvError {
        line,
        reason: reason.into(),
    }
}

fn empty(flight: u32) -> HoverFlight {
    HoverFlight {
        flight,
        dt: 0.0,
        altitude: vec![],
        roll: vec![],
        pitch: vec![],
        yaw: vec![],
        altitude_rate: vec![],
        roll_rate: vec![],
        pitch_rate: vec![],
        yaw_rate: vec![],
        voltage: vec![],
    }
}

fn finish(mut f: HoverFlight, time: &[f64], line: usize) -> Result<HoverFlight, CsvError> {
    if time.len() < 2 {
        return Err(err(
            line,
            format!("flight {} has fewer than two samples", f.flight),
        ));
    }
    let dt = time[1] - time[0];
    if dt.is_nan() || dt <= 0.0 {
        return Err(err(
            line,
            format!("flight {}: time must increase", f.flight),
        ));
    }
    if let Some(k) = time
        .windows(2)
        .position(|w| ((w[1] - w[0]) - dt).abs() > 1e-6 * dt.max(1e-9) + 1e-9)
    {
        return Err(err(
            line + k + 1,
            format!("flight {}: time is not uniformly spaced", f.flight),
        ));
    }
    f.dt = dt;
    Ok(f)
}

/// Parses a flights CSV.
///
/// # Errors
/// [`CsvError`] with the line.
pub fn parse_flights_csv(text: &str) -> Result<Vec<HoverFlight>, CsvError> {
    let mut lines = text.lines().enumerate();
    match lines.next() {
        Some((_, h)) if h.trim() == HEADER => {}
        _ => return Err(err(1, format!("the header must be `{HEADER}`"))),
    }
    let mut out: Vec<HoverFlight> = Vec::new();
    let mut cur: Option<(HoverFlight, Vec<f64>, usize)> = None;
    for (i, l) in lines {
        let line = i + 1;
        if l.trim().is_empty() {
            continue;
        }
        let cols: Vec<&str> = l.split(',').map(str::trim).collect();
        if cols.len() != 14 {
            return Err(err(
                line,
                format!("expected 14 columns, got {}", cols.len()),
            ));
        }
        let flight: u32 = cols[0].parse().map_err(|_| {
            err(
                line,
                format!("flight must be a non-negative integer, got {:?}", cols[0]),
            )
        })?;
        let mut v = [0.0f64; 13];
        for (k, c) in cols[1..].iter().enumerate() {
            v[k] = c
                .parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .ok_or_else(|| {
                    err(
                        line,
                        format!("column {} must be a finite number, got {c:?}", k + 2),
                    )
                })?;
        }
        if cur.as_ref().is_none_or(|(f, _, _)| f.flight != flight) {
            if let Some((f, t, l0)) = cur.take() {
                if flight <= f.flight {
                    return Err(err(
                        line,
                        format!(
                            "flight {flight} after flight {}: flights must increase",
                            f.flight
                        ),
                    ));
                }
                out.push(finish(f, &t, l0)?);
            }
            cur = Some((empty(flight), Vec::new(), line));
        }
        let (f, t, _) = cur.as_mut().expect("set above");
        t.push(v[0]);
        f.altitude.push(v[1]);
        f.roll.push(v[2]);
        f.pitch.push(v[3]);
        f.yaw.push(v[4]);
        f.altitude_rate.push(v[5]);
        f.roll_rate.push(v[6]);
        f.pitch_rate.push(v[7]);
        f.yaw_rate.push(v[8]);
        f.voltage.push([v[9], v[10], v[11], v[12]]);
    }
    if let Some((f, t, l0)) = cur {
        out.push(finish(f, &t, l0)?);
    }
    Ok(out)
}

/// Writes flights as CSV.
pub fn write_flights_csv<'a>(flights: impl IntoIterator<Item = &'a HoverFlight>) -> String {
    let mut s = String::new();
    s.push_str(HEADER);
    s.push('\n');
    for f in flights {
        for k in 0..f.altitude.len() {
            let v = f.voltage[k];
            let _ = writeln!(
                s,
                "{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
                f.flight,
                k as f64 * f.dt,
                f.altitude[k],
                f.roll[k],
                f.pitch[k],
                f.yaw[k],
                f.altitude_rate[k],
                f.roll_rate[k],
                f.pitch_rate[k],
                f.yaw_rate[k],
                v[0],
                v[1],
                v[2],
                v[3]
            );
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_line_numbers() {
        let mut f = empty(3);
        f.dt = 0.01;
        for k in 0..5 {
            let x = f64::from(k);
            f.altitude.push(1.1 + x * 1e-3);
            f.roll.push(0.0);
            f.pitch.push(0.0);
            f.yaw.push(0.0);
            f.altitude_rate.push(0.0);
            f.roll_rate.push(0.0);
            f.pitch_rate.push(0.0);
            f.yaw_rate.push(0.0);
            f.voltage.push([1.0, 1.1, 1.2, 1.3 + x]);
        }
        let text = write_flights_csv([&f]);
        let back = parse_flights_csv(&text).unwrap();
        assert_eq!(back.len(), 1);
        assert_eq!(back[0].voltage, f.voltage);
        assert!((back[0].dt - 0.01).abs() < 1e-12);
        let bad = text.replacen("1.1,1.2", "1.1,x", 1);
        assert_eq!(parse_flights_csv(&bad).unwrap_err().line, 2);
    }
}
