//! A fast reader for the one JSON shape that arrives thousands of times a second: an uploaded
//! cycle, `{"cycle": 3, "dt": 0.005, "voltage": [...], "current": [...], "speed": [...]}`, or
//! an array of them.
//!
//! serde_json's correctly rounded float path costs ≈ 440 instructions per number, more than
//! half of the server's work per JSON upload; this reader scans the sample arrays in place and
//! converts each number with `fast-float2` (also correctly rounded, so the same bits). It is
//! only a fast path: it accepts strict JSON of exactly that shape (the five fields once each,
//! unescaped keys, numbers in JSON's grammar that fit their type) and answers `None` for
//! anything else, well-formed or not, so that the caller parses the body with
//! [`super::json::parse`], which gives the value or the error it always did. Whatever this
//! reader accepts, [`super::json::parse`] accepts too and reads as the same values, bit for bit
//! (`tests` below and the property test compare them).

/// One cycle as the upload body spells it.
#[derive(Clone, Debug, PartialEq)]
pub struct CycleJson {
    /// Cycle index.
    pub cycle: u32,
    /// Sample period (s).
    pub dt: f64,
    /// Voltage samples (V).
    pub voltage: Vec<f64>,
    /// Current samples (A).
    pub current: Vec<f64>,
    /// Speed samples (rad/s).
    pub speed: Vec<f64>,
}

/// One cycle (a JSON object), or `None`: parse it the general way.
pub fn one(bytes: &[u8]) -> Option<CycleJson> {
    let mut p = Reader { b: bytes, i: 0 };
    p.ws();
    let c = p.object()?;
    p.ws();
    (p.i == bytes.len()).then_some(c)
}

/// A batch (a JSON array of cycles), or `None`: parse it the general way.
pub fn batch(bytes: &[u8]) -> Option<Vec<CycleJson>> {
    let mut p = Reader { b: bytes, i: 0 };
    p.ws();
    p.eat(b'[')?;
    p.ws();
    let mut out = Vec::new();
    if p.peek() == Some(b']') {
        p.i += 1;
    } else {
        loop {
            out.push(p.object()?);
            p.ws();
            match p.next()? {
                b',' => p.ws(),
                b']' => break,
                _ => return None,
            }
        }
    }
    p.ws();
    (p.i == bytes.len()).then_some(out)
}

struct Reader<'a> {
    b: &'a [u8],
    i: usize,
}

impl<'a> Reader<'a> {
    fn peek(&self) -> Option<u8> {
        self.b.get(self.i).copied()
    }

    fn next(&mut self) -> Option<u8> {
        let c = self.peek()?;
        self.i += 1;
        Some(c)
    }

    fn eat(&mut self, c: u8) -> Option<()> {
        (self.next()? == c).then_some(())
    }

    /// JSON's four whitespace characters.
    fn ws(&mut self) {
        while let Some(b' ' | b'\t' | b'\n' | b'\r') = self.peek() {
            self.i += 1;
        }
    }

    /// A key without escapes (a key with one goes the general way).
    fn key(&mut self) -> Option<&'a [u8]> {
        self.eat(b'"')?;
        let start = self.i;
        loop {
            match self.next()? {
                b'"' => return Some(&self.b[start..self.i - 1]),
                b'\\' | 0..=0x1f => return None,
                _ => {}
            }
        }
    }

    fn object(&mut self) -> Option<CycleJson> {
        self.eat(b'{')?;
        let (mut cycle, mut dt) = (None, None);
        let (mut voltage, mut current, mut speed) = (None, None, None);
        loop {
            self.ws();
            let key = self.key()?;
            self.ws();
            self.eat(b':')?;
            self.ws();
            // A repeated field goes the general way (serde names it).
            let hint = voltage.as_ref().map_or(0, Vec::len);
            match key {
                b"cycle" if cycle.is_none() => cycle = Some(self.integer()?),
                b"dt" if dt.is_none() => dt = Some(self.number()?),
                b"voltage" if voltage.is_none() => voltage = Some(self.array(hint)?),
                b"current" if current.is_none() => current = Some(self.array(hint)?),
                b"speed" if speed.is_none() => speed = Some(self.array(hint)?),
                _ => return None,
            }
            self.ws();
            match self.next()? {
                b',' => {}
                b'}' => break,
                _ => return None,
            }
        }
        Some(CycleJson {
            cycle: cycle?,
            dt: dt?,
            voltage: voltage?,
            current: current?,
            speed: speed?,
        })
    }

    fn array(&mut self, hint: usize) -> Option<Vec<f64>> {
        self.eat(b'[')?;
        let mut out = Vec::with_capacity(hint);
        self.ws();
        if self.peek() == Some(b']') {
            self.i += 1;
            return Some(out);
        }
        loop {
            out.push(self.number()?);
            self.ws();
            match self.next()? {
                b',' => self.ws(),
                b']' => return Some(out),
                _ => return None,
            }
        }
    }

    /// The extent of a number in JSON's grammar, `-?(0|[1-9][0-9]*)(\.[0-9]+)?([eE][+-]?[0-9]+)?`,
    /// and whether it has a fraction or an exponent.
    fn token(&mut self) -> Option<(&'a [u8], bool)> {
        let start = self.i;
        let digits = |r: &mut Self| {
            let s = r.i;
            while let Some(b'0'..=b'9') = r.peek() {
                r.i += 1;
            }
            r.i - s
        };
        if self.peek() == Some(b'-') {
            self.i += 1;
        }
        match self.peek()? {
            b'0' => self.i += 1,
            b'1'..=b'9' => {
                digits(self);
            }
            _ => return None,
        }
        let mut float = false;
        if self.peek() == Some(b'.') {
            self.i += 1;
            if digits(self) == 0 {
                return None;
            }
            float = true;
        }
        if let Some(b'e' | b'E') = self.peek() {
            self.i += 1;
            if let Some(b'+' | b'-') = self.peek() {
                self.i += 1;
            }
            if digits(self) == 0 {
                return None;
            }
            float = true;
        }
        Some((&self.b[start..self.i], float))
    }

    /// A finite number as serde_json reads it into an `f64`: an integer token as the integer
    /// converted (`-0` as −0.0, as serde reads it), anything else correctly rounded.
    fn number(&mut self) -> Option<f64> {
        let (t, float) = self.token()?;
        let x = if float {
            fast_float2::parse::<f64, _>(t).ok()?
        } else {
            // At most 18 digits fit an i64 whatever they are; longer integers go the general way.
            if t.len() > 19 || (t.len() == 19 && t[0] != b'-') {
                return None;
            }
            let (neg, digits) = match t.split_first() {
                Some((b'-', rest)) => (true, rest),
                _ => (false, t),
            };
            let n = digits
                .iter()
                .fold(0i64, |n, d| n * 10 + i64::from(d - b'0'));
            // Rounding is symmetric, so negating after the conversion is the same; and `-0`
            // stays −0.0.
            if neg { -(n as f64) } else { n as f64 }
        };
        x.is_finite().then_some(x)
    }

    /// A `u32` written as an integer token (`2.0` and the like go the general way).
    fn integer(&mut self) -> Option<u32> {
        let (t, float) = self.token()?;
        if float || t.first() == Some(&b'-') || t.len() > 10 {
            return None;
        }
        let n = t.iter().fold(0u64, |n, d| n * 10 + u64::from(d - b'0'));
        u32::try_from(n).ok()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::Deserialize;

    #[derive(Debug, Deserialize, PartialEq)]
    #[serde(deny_unknown_fields)]
    struct Body {
        cycle: u32,
        dt: f64,
        voltage: Vec<f64>,
        current: Vec<f64>,
        speed: Vec<f64>,
    }

    fn general(text: &str) -> Option<Body> {
        super::super::json::parse::<Body>(text.as_bytes()).ok()
    }

    fn bits(v: &[f64]) -> Vec<u64> {
        v.iter().map(|x| x.to_bits()).collect()
    }

    /// Whatever the fast reader accepts, the general parser reads as the same bits.
    fn agrees(text: &str) -> bool {
        let fast = one(text.as_bytes());
        if let Some(f) = &fast {
            let g = general(text).unwrap_or_else(|| panic!("general refused {text}"));
            assert_eq!(f.cycle, g.cycle, "{text}");
            assert_eq!(f.dt.to_bits(), g.dt.to_bits(), "{text}");
            assert_eq!(bits(&f.voltage), bits(&g.voltage), "{text}");
            assert_eq!(bits(&f.current), bits(&g.current), "{text}");
            assert_eq!(bits(&f.speed), bits(&g.speed), "{text}");
        }
        fast.is_some()
    }

    fn doc(numbers: &str) -> String {
        format!(
            r#"{{"cycle": 7, "dt": 0.005, "voltage": [{numbers}], "current": [], "speed": [1]}}"#
        )
    }

    #[test]
    fn numbers_read_as_serde_reads_them() {
        for n in [
            "0",
            "-0",
            "-0.0",
            "1",
            "10",
            "-17",
            "0.1",
            "1e5",
            "1E5",
            "1e+5",
            "1.5e-3",
            "2.2250738585072014e-308",
            "4.9e-324",
            "1e-400",
            "-1e-400",
            "1.7976931348623157e308",
            "123456789012345678",
            "-123456789012345678",
            "9007199254740993",
            "0.30000000000000004",
            "3.141592653589793238462643383279",
            "1.00000000000000011102230246251565404236316680908203125",
        ] {
            assert!(agrees(&doc(n)), "{n} should take the fast path");
        }
    }

    #[test]
    fn anything_else_goes_the_general_way() {
        // Not JSON, not this shape, or not representable: the fast reader declines.
        for n in [
            "01",
            "+1",
            ".5",
            "1.",
            "1e",
            "1e+",
            "-",
            "NaN",
            "Infinity",
            "1e400",
            "-1e999",
            "0x10",
            "1,",
            "[1]",
            "\"1\"",
            "null",
            "12345678901234567890",
        ] {
            assert!(!agrees(&doc(n)), "{n} should go the general way");
        }
        for text in [
            r#"{"cycle": 7, "dt": 0.005, "voltage": [], "current": []}"#,
            r#"{"cycle": 7, "dt": 0.005, "voltage": [], "current": [], "speed": [], "x": 1}"#,
            r#"{"cycle": 7, "cycle": 8, "dt": 0.005, "voltage": [], "current": [], "speed": []}"#,
            r#"{"cycle": 7.0, "dt": 0.005, "voltage": [], "current": [], "speed": []}"#,
            r#"{"cycle": -1, "dt": 0.005, "voltage": [], "current": [], "speed": []}"#,
            r#"{"cycle": 4294967296, "dt": 0.005, "voltage": [], "current": [], "speed": []}"#,
            r#"{"cy\u0063le": 7, "dt": 0.005, "voltage": [], "current": [], "speed": []}"#,
            r#"{"cycle": 7, "dt": 0.005, "voltage": [1,], "current": [], "speed": []}"#,
            r#"{"cycle": 7, "dt": 0.005, "voltage": [], "current": [], "speed": [],}"#,
            r#"{"cycle": 7, "dt": 0.005, "voltage": [], "current": [], "speed": []} x"#,
            r#"{"cycle": 7, "dt": 0.005, "voltage": [], "current": [], "speed": [] "#,
            "{}",
            "",
        ] {
            assert!(!agrees(text), "{text} should go the general way");
        }
    }

    #[test]
    fn whitespace_order_and_batches() {
        let text = " \n{\r\n\t\"speed\" : [ 1 , 2 ] , \"voltage\":[3.5],\"current\":[0],\"dt\":1e-3,\"cycle\":4294967295}\n ";
        assert!(agrees(text));
        let b = batch(format!("[{text}, {}]", doc("1,2")).as_bytes()).unwrap();
        assert_eq!(b.len(), 2);
        assert_eq!(b[0].cycle, u32::MAX);
        assert_eq!(b[1].voltage, vec![1.0, 2.0]);
        assert_eq!(batch(b" [ ] ").unwrap(), vec![]);
        assert!(batch(b"[1]").is_none());
        assert!(batch(format!("[{text},]").as_bytes()).is_none());
    }

    #[test]
    fn random_numbers_read_the_same_bits() {
        // Decimal spellings of random doubles (shortest, with extra digits, with exponents).
        let mut s = 0x9e37_79b9_7f4a_7c15u64;
        let mut numbers = Vec::new();
        for _ in 0..20_000 {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            let x = f64::from_bits(s);
            if !x.is_finite() {
                continue;
            }
            let plain = format!("{x}");
            numbers.push(match s % 4 {
                // `Display` never uses an exponent: a long integer spelling goes the general way.
                0 if plain.contains('.') || plain.len() <= 18 => plain,
                0 => format!("{x:e}"),
                1 => format!("{x:e}"),
                2 => format!("{:.17e}", x),
                _ => format!("{}", (s % 100_000) as f64 / 997.0),
            });
        }
        assert!(agrees(&doc(&numbers.join(","))));
    }
}
