//! `motor-phm healthcheck`: asks a running server's `GET /healthz` and exits 0 only when it
//! answers 200 with `{"status":"serving"}`.
//!
//! It exists so a `FROM scratch` image can have a Docker `HEALTHCHECK` without a shell or
//! curl. It speaks plain HTTP/1.1 over a blocking `std::net` socket (no async runtime, no
//! extra crates), with one timeout covering connect, write and read.

use anyhow::{Context, Result, bail};
use std::io::{Read, Write};
use std::net::{IpAddr, Ipv4Addr, Ipv6Addr, SocketAddr, TcpStream};
use std::time::{Duration, Instant};

/// `motor-phm healthcheck` options.
#[derive(clap::Args, Clone, Debug)]
pub struct HealthcheckArgs {
    /// The server's REST address. An unspecified address (0.0.0.0, [::], as a server in a
    /// container listens on) is checked on the matching loopback address.
    #[arg(long, env = "HTTP_ADDR", default_value = "127.0.0.1:8080")]
    pub http_addr: SocketAddr,
    /// Give up after this many milliseconds (connect, send and read together).
    #[arg(long, default_value_t = 3000)]
    pub timeout_ms: u64,
}

/// Runs the check.
///
/// # Errors
/// The server cannot be reached in time, or it answered anything but 200 `serving`.
pub fn run(args: &HealthcheckArgs) -> Result<()> {
    let addr = probe_addr(args.http_addr);
    let timeout = Duration::from_millis(args.timeout_ms.max(1));
    let (status, body) = get_healthz(addr, timeout)?;
    let serving = serde_json::from_str::<serde_json::Value>(&body)
        .ok()
        .is_some_and(|v| v["status"] == "serving");
    if status != 200 || !serving {
        bail!("http://{addr}/healthz answered {status}: {}", body.trim());
    }
    println!("serving");
    Ok(())
}

/// The address to connect to for a listen address: unspecified becomes loopback.
fn probe_addr(listen: SocketAddr) -> SocketAddr {
    match listen.ip() {
        IpAddr::V4(ip) if ip.is_unspecified() => {
            SocketAddr::new(IpAddr::V4(Ipv4Addr::LOCALHOST), listen.port())
        }
        IpAddr::V6(ip) if ip.is_unspecified() => {
            SocketAddr::new(IpAddr::V6(Ipv6Addr::LOCALHOST), listen.port())
        }
        _ => listen,
    }
}

/// `GET /healthz` with `Connection: close`; returns the status code and the body.
fn get_healthz(addr: SocketAddr, timeout: Duration) -> Result<(u16, String)> {
    let deadline = Instant::now() + timeout;
    let left = || {
        deadline
            .checked_duration_since(Instant::now())
            .filter(|d| !d.is_zero())
            .with_context(|| format!("http://{addr}/healthz: timed out after {timeout:?}"))
    };
    let mut stream = TcpStream::connect_timeout(&addr, timeout)
        .with_context(|| format!("connecting to {addr}"))?;
    stream.set_write_timeout(Some(left()?))?;
    write!(
        stream,
        "GET /healthz HTTP/1.1\r\nHost: {addr}\r\nAccept: application/json\r\nConnection: close\r\n\r\n"
    )
    .with_context(|| format!("sending to {addr}"))?;
    let mut raw = Vec::new();
    let mut buf = [0u8; 4096];
    loop {
        stream.set_read_timeout(Some(left()?))?;
        match stream.read(&mut buf) {
            Ok(0) => break,
            Ok(n) => raw.extend_from_slice(&buf[..n]),
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e).with_context(|| format!("reading from {addr}")),
        }
        if raw.len() > 1 << 20 {
            bail!("http://{addr}/healthz: answer larger than 1 MiB");
        }
    }
    parse_response(&raw).with_context(|| format!("http://{addr}/healthz: malformed answer"))
}

/// Splits an HTTP/1.1 response into status and body (identity or chunked encoding).
fn parse_response(raw: &[u8]) -> Result<(u16, String)> {
    let text = String::from_utf8_lossy(raw);
    let (head, body) = text.split_once("\r\n\r\n").context("no end of headers")?;
    let mut lines = head.split("\r\n");
    let status_line = lines.next().context("no status line")?;
    let status: u16 = status_line
        .split_whitespace()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .with_context(|| format!("bad status line {status_line:?}"))?;
    let chunked = lines.any(|l| {
        l.split_once(':').is_some_and(|(k, v)| {
            k.trim().eq_ignore_ascii_case("transfer-encoding")
                && v.trim().eq_ignore_ascii_case("chunked")
        })
    });
    let body = if chunked {
        dechunk(body)?
    } else {
        body.to_owned()
    };
    Ok((status, body))
}

fn dechunk(mut rest: &str) -> Result<String> {
    let mut out = String::new();
    loop {
        let (size, after) = rest.split_once("\r\n").context("truncated chunk size")?;
        let size = usize::from_str_radix(size.split(';').next().unwrap_or("").trim(), 16)
            .with_context(|| format!("bad chunk size {size:?}"))?;
        if size == 0 {
            return Ok(out);
        }
        let chunk = after.get(..size).context("truncated chunk")?;
        out.push_str(chunk);
        rest = after.get(size..).unwrap_or("").trim_start_matches("\r\n");
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unspecified_listen_addresses_are_probed_on_loopback() {
        assert_eq!(
            probe_addr("0.0.0.0:8080".parse().unwrap()),
            "127.0.0.1:8080".parse().unwrap()
        );
        assert_eq!(
            probe_addr("[::]:9".parse().unwrap()),
            "[::1]:9".parse().unwrap()
        );
        assert_eq!(
            probe_addr("10.1.2.3:80".parse().unwrap()),
            "10.1.2.3:80".parse().unwrap()
        );
    }

    #[test]
    fn parses_identity_and_chunked_answers() {
        let plain = b"HTTP/1.1 200 OK\r\ncontent-length: 20\r\n\r\n{\"status\":\"serving\"}";
        assert_eq!(
            parse_response(plain).unwrap(),
            (200, "{\"status\":\"serving\"}".to_owned())
        );
        let chunked = b"HTTP/1.1 500 Internal\r\nTransfer-Encoding: chunked\r\n\r\n4\r\nabcd\r\n2\r\nef\r\n0\r\n\r\n";
        assert_eq!(parse_response(chunked).unwrap(), (500, "abcdef".to_owned()));
        assert!(parse_response(b"garbage").is_err());
        assert!(parse_response(b"HTTP/1.1 abc\r\n\r\n").is_err());
    }

    #[test]
    fn a_closed_port_fails_fast() {
        // Bind then drop a listener: nothing listens on that loopback port any more.
        let port = std::net::TcpListener::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port();
        let args = HealthcheckArgs {
            http_addr: SocketAddr::from(([127, 0, 0, 1], port)),
            timeout_ms: 2000,
        };
        let err = run(&args).unwrap_err();
        assert!(format!("{err:#}").contains("connecting"), "{err:#}");
    }
}
