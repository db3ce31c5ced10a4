//! Shared harness of the container tests: the gate (a Docker engine and a prebuilt static
//! binary), the `FROM scratch` image built from that binary, containers on the host network
//! with every listener on 127.0.0.1, and cleanup of everything a test made.
//!
//! The tests use only images they build themselves (no registry is needed or contacted).
//! - `MOTOR_PHM_STATIC_BIN`: path of a static `motor-phm` (`RUSTFLAGS="-C
//!   target-feature=+crt-static" cargo build --release --target <host triple>`). Without it,
//!   or without a Docker engine, the tests print why and pass vacuously...
//! - ...unless `MOTOR_PHM_REQUIRE_DOCKER=1` (what `.ci/run` sets when the machine has an engine):
//!   then a missing prerequisite fails the test.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// The Dockerfile the tests build (relative to the crate root).
pub const DOCKERFILE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/docker/Dockerfile.scratch");

/// Runs `docker ARGS` and returns its output (never panics on a non-zero exit).
pub fn docker(args: &[&str]) -> Output {
    Command::new("docker")
        .args(args)
        .output()
        .unwrap_or_else(|e| panic!("cannot run docker {args:?}: {e}"))
}

/// Runs `docker ARGS`, panics with its stderr unless it succeeds; returns trimmed stdout.
pub fn docker_ok(args: &[&str]) -> String {
    let out = docker(args);
    assert!(
        out.status.success(),
        "docker {args:?} failed ({}): {}{}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).trim().to_owned()
}

/// The static binary to put in the image, or `None` (after saying why) when the test must be
/// skipped. Panics instead of skipping when `MOTOR_PHM_REQUIRE_DOCKER=1`.
pub fn gate(test: &str) -> Option<PathBuf> {
    let reason = match (engine(), std::env::var_os("MOTOR_PHM_STATIC_BIN")) {
        (Err(e), _) => format!("no Docker engine ({e})"),
        (Ok(_), None) => "MOTOR_PHM_STATIC_BIN is not set (build a static release binary: see \
                          docker/Dockerfile.scratch)"
            .to_owned(),
        (Ok(_), Some(p)) => {
            let p = PathBuf::from(p);
            match check_static(&p) {
                Ok(()) => return Some(p),
                Err(e) => format!("MOTOR_PHM_STATIC_BIN={}: {e}", p.display()),
            }
        }
    };
    if std::env::var("MOTOR_PHM_REQUIRE_DOCKER").as_deref() == Ok("1") {
        panic!("{test}: MOTOR_PHM_REQUIRE_DOCKER=1 but {reason}");
    }
    eprintln!("SKIPPED {test}: {reason}");
    None
}

fn engine() -> Result<String, String> {
    match Command::new("docker")
        .args(["version", "--format", "{{.Server.Version}}"])
        .output()
    {
        Ok(o) if o.status.success() => Ok(String::from_utf8_lossy(&o.stdout).trim().to_owned()),
        Ok(o) => Err(String::from_utf8_lossy(&o.stderr).trim().to_owned()),
        Err(e) => Err(e.to_string()),
    }
}

/// The file is a 64-bit ELF executable with no program interpreter (statically linked): a
/// `FROM scratch` image has no dynamic loader or libc.
fn check_static(path: &Path) -> Result<(), String> {
    let b = std::fs::read(path).map_err(|e| e.to_string())?;
    if b.len() < 64 || &b[..4] != b"\x7fELF" || b[4] != 2 || b[5] != 1 {
        return Err("not a little-endian 64-bit ELF file".into());
    }
    let u16_at = |o: usize| u16::from_le_bytes([b[o], b[o + 1]]) as usize;
    let phoff = u64::from_le_bytes(b[0x20..0x28].try_into().unwrap()) as usize;
    let (phentsize, phnum) = (u16_at(0x36), u16_at(0x38));
    for i in 0..phnum {
        let o = phoff + i * phentsize;
        let p_type = b
            .get(o..o + 4)
            .map(|s| u32::from_le_bytes(s.try_into().unwrap()))
            .ok_or("truncated program headers")?;
        if p_type == 3 {
            return Err("dynamically linked (has PT_INTERP); build with \
                        RUSTFLAGS=\"-C target-feature=+crt-static\" --target <host triple>"
                .into());
        }
    }
    Ok(())
}

/// A unique suffix for names this process creates.
pub fn unique(prefix: &str) -> String {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .subsec_nanos();
    format!("{prefix}-{}-{nanos:08x}", std::process::id())
}

/// A free TCP port on 127.0.0.1 (bound and released; the container binds it next).
pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// Everything a test made in the engine, removed on drop (also when the test panics).
pub struct Scope {
    containers: Mutex<Vec<String>>,
    volumes: Mutex<Vec<String>>,
    images: Mutex<Vec<String>>,
    /// The label of the untagged stage image the legacy builder keeps (Dockerfile.scratch).
    build_label: Option<String>,
}

impl Scope {
    /// Builds the scratch image from `bin` in a context holding just the binary; returns the
    /// scope and the image tag.
    pub fn with_image(bin: &Path, name: &str) -> (Self, String) {
        let ctx = tempfile::tempdir().unwrap();
        std::fs::copy(bin, ctx.path().join("motor-phm")).unwrap();
        let tag = format!("{}:test", unique(name));
        let label = format!("BUILD_LABEL={tag}");
        let scope = Self {
            containers: Mutex::default(),
            volumes: Mutex::default(),
            images: Mutex::new(vec![tag.clone()]),
            build_label: Some(tag.clone()),
        };
        let started = Instant::now();
        docker_ok(&[
            "build",
            "--quiet",
            "--file",
            DOCKERFILE,
            "--build-arg",
            &label,
            "--tag",
            &tag,
            ctx.path().to_str().unwrap(),
        ]);
        eprintln!("built {tag} in {:?}", started.elapsed());
        (scope, tag)
    }

    /// A named volume, removed at the end.
    pub fn volume(&self, name: &str) -> String {
        let v = unique(name);
        docker_ok(&["volume", "create", &v]);
        self.volumes.lock().unwrap().push(v.clone());
        v
    }

    /// Remembers a container for removal.
    pub fn track_container(&self, name: &str) {
        self.containers.lock().unwrap().push(name.to_owned());
    }
}

impl Drop for Scope {
    fn drop(&mut self) {
        for c in self.containers.lock().unwrap().drain(..) {
            let _ = docker(&["rm", "--force", "--volumes", &c]);
        }
        for v in self.volumes.lock().unwrap().drain(..) {
            let _ = docker(&["volume", "rm", "--force", &v]);
        }
        for i in self.images.lock().unwrap().drain(..) {
            let _ = docker(&["rmi", "--force", &i]);
        }
        if let Some(label) = self.build_label.take() {
            let filter = format!("label=org.motor-phm.build={label}");
            let _ = docker(&["image", "prune", "--force", "--filter", &filter]);
        }
    }
}

/// One server container on the host network, REST and gRPC on their own 127.0.0.1 ports.
#[derive(Clone, Debug)]
pub struct Server {
    pub name: String,
    pub http_port: u16,
    pub grpc_port: u16,
}

impl Server {
    /// `docker run -d` of `image` with `env` (KEY=VALUE) and optional volume on /data;
    /// listens on fresh 127.0.0.1 ports. Health is probed every second.
    pub fn run(scope: &Scope, image: &str, name: &str, volume: Option<&str>, env: &[&str]) -> Self {
        let s = Self {
            name: unique(name),
            http_port: free_port(),
            grpc_port: free_port(),
        };
        s.create(scope, image, volume, env);
        docker_ok(&["start", &s.name]);
        s
    }

    fn create(&self, scope: &Scope, image: &str, volume: Option<&str>, env: &[&str]) {
        let http = format!("HTTP_ADDR=127.0.0.1:{}", self.http_port);
        let grpc = format!("GRPC_ADDR=127.0.0.1:{}", self.grpc_port);
        let mount = volume.map(|v| format!("{v}:/data"));
        let mut args: Vec<&str> = vec![
            "create",
            "--name",
            &self.name,
            "--network",
            "host",
            "--health-interval",
            "1s",
            "--health-start-period",
            "30s",
            "--env",
            &http,
            "--env",
            &grpc,
            "--env",
            "NO_COLOR=1",
        ];
        if let Some(m) = &mount {
            args.extend(["--volume", m]);
        }
        for e in env {
            args.extend(["--env", e]);
        }
        args.push(image);
        scope.track_container(&self.name);
        docker_ok(&args);
    }

    pub fn http(&self, path: &str) -> String {
        format!("http://127.0.0.1:{}{path}", self.http_port)
    }

    pub fn grpc_url(&self) -> String {
        format!("http://127.0.0.1:{}", self.grpc_port)
    }

    /// The container's `State.<field>` (`Status`, `ExitCode`, `Health.Status`, ...).
    pub fn state(&self, field: &str) -> String {
        docker_ok(&[
            "inspect",
            "--format",
            &format!("{{{{.State.{field}}}}}"),
            &self.name,
        ])
    }

    /// Waits until the image's HEALTHCHECK (`motor-phm healthcheck`) reports healthy.
    pub fn wait_healthy(&self, timeout: Duration) {
        let start = Instant::now();
        loop {
            let status = self.state("Health.Status");
            if status == "healthy" {
                return;
            }
            let running = self.state("Running");
            assert!(
                running == "true" && start.elapsed() < timeout,
                "{} not healthy after {:?} (health {status}, running {running}); logs:\n{}",
                self.name,
                start.elapsed(),
                self.logs()
            );
            std::thread::sleep(Duration::from_millis(200));
        }
    }

    /// stdout and stderr of the container so far.
    pub fn logs(&self) -> String {
        let out = docker(&["logs", &self.name]);
        format!(
            "{}{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        )
    }

    /// Waits until the container has exited; returns its exit code.
    pub fn wait_exit(&self) -> i32 {
        docker_ok(&["wait", &self.name]).parse().unwrap()
    }
}
