//! The `ray` executor's cluster: the one a run names (`executor.address`), or a local one the
//! run starts on first use and stops when it ends.
//!
//! A local cluster is `ray start --head --block` from the evaluator's venv, in its own process
//! group, bound to 127.0.0.1 with a fresh auth token (Ray 2.61 requires one), usage stats and
//! the dashboard off, a bounded object store, and a short temporary folder (Ray's socket paths
//! must stay under 107 bytes). It dies with the host (`PR_SET_PDEATHSIG`) and is stopped with
//! its whole process group on drop. Shards reach it through [`agentic_backend::Ray`].

use std::io::Read;
use std::os::unix::process::CommandExt;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};

/// Bytes of shared memory a local cluster's object store may use: shards return a few
/// kilobytes each, and a small `/dev/shm` must not make Ray refuse to start.
const OBJECT_STORE_BYTES: u64 = 100 * 1024 * 1024;

/// How long a local head may take to accept connections.
const START_TIMEOUT: Duration = Duration::from_secs(90);

/// A Ray head this process started; stopped on drop.
pub struct LocalCluster {
    child: Child,
    pub ray: agentic_backend::Ray,
    temp: tempfile::TempDir,
}

impl LocalCluster {
    /// Starts a head with `cpus` CPUs from `venv`'s Ray and waits until it accepts connections.
    pub fn start(venv: &Path, cpus: usize) -> Result<LocalCluster> {
        let exe = venv.join("bin/ray");
        if !exe.is_file() {
            bail!("executor.kind: ray: {} is missing; Ray is installed into the backend venv by scripts/setup-python.sh", exe.display());
        }
        let port = std::net::TcpListener::bind("127.0.0.1:0")?.local_addr()?.port();
        let token = fresh_token()?;
        let temp = tempfile::Builder::new().prefix("ar-ray-").tempdir_in("/tmp").context("a temporary folder for the local Ray cluster")?;
        let log = std::fs::File::create(temp.path().join("head.log"))?;
        let mut cmd = Command::new(&exe);
        cmd.args(["start", "--head", "--block", "--disable-usage-stats", "--include-dashboard=false", "--node-ip-address=127.0.0.1"])
            .arg(format!("--port={port}"))
            .arg(format!("--num-cpus={cpus}"))
            .arg(format!("--object-store-memory={OBJECT_STORE_BYTES}"))
            .arg(format!("--temp-dir={}", temp.path().display()))
            .env("RAY_AUTH_TOKEN", &token)
            .env("RAY_USAGE_STATS_ENABLED", "0")
            .stdin(Stdio::null())
            .stdout(log.try_clone()?)
            .stderr(log)
            .process_group(0);
        // SAFETY: prctl in the child before exec only sets its own parent-death signal.
        unsafe {
            cmd.pre_exec(|| {
                libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL);
                Ok(())
            });
        }
        // From the long-lived spawner thread: the death signal follows the forking thread, and the
        // first shard's thread, which gets here, ends long before the run does.
        let child = agentic_backend::spawn(cmd).with_context(|| format!("starting {}", exe.display()))?;
        let mut cluster = LocalCluster { child, ray: agentic_backend::Ray { address: format!("127.0.0.1:{port}"), token: Some(token) }, temp };
        let began = Instant::now();
        while std::net::TcpStream::connect_timeout(&([127, 0, 0, 1], port).into(), Duration::from_millis(200)).is_err() {
            if let Ok(Some(status)) = cluster.child.try_wait() {
                bail!("the local Ray head exited ({status}) before it accepted connections:\n{}", cluster.log_tail());
            }
            if began.elapsed() > START_TIMEOUT {
                bail!("the local Ray head did not accept connections within {} s:\n{}", START_TIMEOUT.as_secs(), cluster.log_tail());
            }
            std::thread::sleep(Duration::from_millis(200));
        }
        Ok(cluster)
    }

    fn log_tail(&self) -> String {
        let mut text = String::new();
        let _ = std::fs::File::open(self.temp.path().join("head.log")).and_then(|mut f| f.read_to_string(&mut text));
        text.lines().rev().take(20).collect::<Vec<_>>().into_iter().rev().collect::<Vec<_>>().join("\n")
    }
}

impl Drop for LocalCluster {
    fn drop(&mut self) {
        let group = self.child.id() as i32;
        // SAFETY: signals only the cluster's own process group.
        unsafe {
            libc::killpg(group, libc::SIGTERM);
        }
        let began = Instant::now();
        while began.elapsed() < Duration::from_secs(5) && matches!(self.child.try_wait(), Ok(None)) {
            std::thread::sleep(Duration::from_millis(100));
        }
        // SAFETY: as above; whatever of the group is left is killed.
        unsafe {
            libc::killpg(group, libc::SIGKILL);
        }
        let _ = self.child.wait();
    }
}

/// 32 random bytes from the kernel, hex: the local cluster's auth token.
fn fresh_token() -> Result<String> {
    let mut bytes = [0u8; 32];
    std::fs::File::open("/dev/urandom")?.read_exact(&mut bytes)?;
    Ok(bytes.iter().map(|b| format!("{b:02x}")).collect())
}
