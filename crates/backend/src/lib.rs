//! The Python backend, reached through a pyo3 worker subprocess.
//!
//! [`call`] runs one `module:function` entry point in a worker for its [`Config`],
//! starting the worker lazily and reusing it across calls so imports stay warm. The host keeps
//! every guarantee on its side of the pipe: the descriptor's timeout is enforced by killing
//! the worker's whole process group, and an exception, a crash or a timeout becomes a
//! [`CallEnd`] the invocation pipeline turns into an error envelope. A worker that timed out
//! or died is discarded; the next call gets a fresh one.

pub mod protocol;

use std::collections::HashMap;
use std::io::{BufRead, BufReader, Read, Write};
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::PathBuf;
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::mpsc::{Receiver, RecvTimeoutError, channel};
use std::sync::{Mutex, OnceLock};
use std::time::{Duration, Instant};

use serde_json::Value;

use protocol::{Outcome, Progress, Ready, Reply, ReplyBody, Request};

/// Where the worker finds its code and packages.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct Config {
    /// Prepended to `sys.path`: the folder holding the backend package.
    pub python_path: PathBuf,
    /// A venv whose site-packages are added with `site.addsitedir` (handles `.pth` files).
    pub venv: Option<PathBuf>,
}

/// A Ray cluster that runs Python calls as tasks: the call goes to [`RAY_DRIVER`] in an ordinary
/// worker, which submits the entry point to the cluster and returns its value.
#[derive(Clone, PartialEq, Eq)]
pub struct Ray {
    /// `HOST:PORT` of the cluster, or `auto`.
    pub address: String,
    /// The cluster's auth token when the run started the cluster; otherwise Ray's own
    /// (`RAY_AUTH_TOKEN` or `~/.ray/auth_token`).
    pub token: Option<String>,
}

impl std::fmt::Debug for Ray {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Ray").field("address", &self.address).field("token", &self.token.as_ref().map(|_| "(set)")).finish()
    }
}

/// The driver entry point of the backend package that runs a call as a Ray task.
pub const RAY_DRIVER: &str = "agentic_backend.ray_executor:run";

impl Ray {
    /// The driver's arguments for running `entry(args)` in `cwd` on the cluster, importing the
    /// backend package from `config`'s `python_path` on the node.
    pub fn wrap(&self, config: &Config, entry: &str, args: &Value, cwd: &std::path::Path) -> Value {
        serde_json::json!({
            "entry": entry,
            "args": args,
            "cwd": cwd,
            "address": self.address,
            "token": self.token,
            "python_path": config.python_path,
        })
    }
}

/// Environment variable naming the binary that serves `backend-worker` (default: this one).
pub const WORKER_BIN_ENV: &str = "AGENTIC_ROBOT_BIN";

/// How a call ended, seen from the host.
#[derive(Debug, Clone, PartialEq)]
pub enum CallEnd {
    /// The worker answered: a value, an exception with traceback, or a bad request.
    Answered(Outcome),
    /// The call outlived its timeout; the worker's process group was killed.
    TimedOut,
    /// The caller asked to stop (`stop` returned true); the worker's process group was killed.
    Cancelled,
    /// The worker died mid-call (exit code or signal), or could not be started.
    Crashed { exit_code: Option<i32>, signal: Option<i32>, reason: String },
}

impl std::fmt::Display for CallEnd {
    /// How a call ended, as a person reads it (never the Rust names of the variants).
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            CallEnd::Answered(Outcome::Ok(_)) => f.write_str("answered"),
            CallEnd::Answered(Outcome::Exception { kind, message, .. }) => write!(f, "raised {kind}: {message}"),
            CallEnd::Answered(Outcome::BadRequest(why)) => write!(f, "bad request: {why}"),
            CallEnd::TimedOut => f.write_str("timed out (the worker was killed)"),
            CallEnd::Cancelled => f.write_str("cancelled (the worker was killed)"),
            CallEnd::Crashed { exit_code: Some(code), reason, .. } => write!(f, "the worker exited with status {code}: {reason}"),
            CallEnd::Crashed { signal: Some(signal), reason, .. } => write!(f, "the worker was killed by signal {signal}: {reason}"),
            CallEnd::Crashed { reason, .. } => write!(f, "the worker died: {reason}"),
        }
    }
}

/// Starts `cmd` from one long-lived thread. A child's `PR_SET_PDEATHSIG` fires when the
/// *thread* that forked it exits, so a worker (or a Ray head) started from a short-lived thread
/// (an MCP `tools/call`, a fan-out's shard thread) would be killed as soon as that thread
/// returned; the spawner thread lives as long as the process.
pub fn spawn(cmd: Command) -> std::io::Result<Child> {
    type Job = (Command, std::sync::mpsc::Sender<std::io::Result<Child>>);
    static SPAWNER: OnceLock<Mutex<std::sync::mpsc::Sender<Job>>> = OnceLock::new();
    let spawner = SPAWNER.get_or_init(|| {
        let (tx, rx) = channel::<Job>();
        std::thread::spawn(move || {
            for (mut cmd, reply) in rx {
                let _ = reply.send(cmd.spawn());
            }
        });
        Mutex::new(tx)
    });
    let (reply, answer) = channel();
    spawner.lock().expect("spawner lock").send((cmd, reply)).map_err(|_| std::io::Error::other("the spawner thread is gone"))?;
    answer.recv().map_err(|_| std::io::Error::other("the spawner thread is gone"))?
}

/// How often a running call checks whether its caller asked it to stop.
pub const STOP_POLL: Duration = Duration::from_millis(20);

/// One finished call: how it ended, what the worker wrote to stderr meanwhile, and timings.
#[derive(Debug, Clone)]
pub struct Finished {
    pub end: CallEnd,
    pub stderr: Vec<u8>,
    /// Time spent starting a worker for this call (zero when a warm one was reused).
    pub start: Duration,
    pub elapsed: Duration,
}

/// A live worker process.
pub struct Worker {
    child: Child,
    stdin: ChildStdin,
    lines: Receiver<String>,
    stderr: Receiver<Vec<u8>>,
    next_id: u64,
    pub ready: Ready,
}

/// Bytes of worker stderr kept per call; the rest is dropped.
const STDERR_CAP: usize = 256 * 1024;

impl Worker {
    /// Starts a worker and waits (up to `timeout`) for its ready line.
    pub fn start(config: &Config, timeout: Duration) -> Result<Worker, CallEnd> {
        let exe = match std::env::var_os(WORKER_BIN_ENV) {
            Some(p) => PathBuf::from(p),
            None => std::env::current_exe().map_err(|e| crashed(format!("cannot find the worker binary: {e}")))?,
        };
        let mut cmd = Command::new(&exe);
        cmd.arg("backend-worker").arg("--python-path").arg(&config.python_path);
        if let Some(v) = &config.venv {
            cmd.arg("--venv").arg(v);
        }
        // Threads: numpy/BLAS with more threads than cores slows training by an order of magnitude.
        cmd.env("OMP_NUM_THREADS", "1").env("OPENBLAS_NUM_THREADS", "1").env("PYTHONWARNINGS", "ignore");
        cmd.stdin(Stdio::piped()).stdout(Stdio::piped()).stderr(Stdio::piped()).process_group(0);
        let mut child = spawn(cmd).map_err(|e| crashed(format!("cannot start {} backend-worker: {e}", exe.display())))?;
        let stdin = child.stdin.take().expect("piped");
        let (tx, lines) = channel();
        let stdout = child.stdout.take().expect("piped");
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines() {
                let Ok(line) = line else { break };
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        let (err_tx, stderr) = channel();
        let mut err = child.stderr.take().expect("piped");
        std::thread::spawn(move || {
            let mut buf = [0u8; 8192];
            while let Ok(n) = err.read(&mut buf) {
                if n == 0 || err_tx.send(buf[..n].to_vec()).is_err() {
                    break;
                }
            }
        });
        let mut w = Worker { child, stdin, lines, stderr, next_id: 1, ready: Ready { python: String::new(), executable: String::new(), pid: 0 } };
        match w.lines.recv_timeout(timeout) {
            Ok(line) => match serde_json::from_str::<Ready>(&line) {
                Ok(ready) => {
                    w.ready = ready;
                    Ok(w)
                }
                Err(e) => Err(w.die(format!("the worker's first line is not a ready line ({e}): {line}"))),
            },
            Err(RecvTimeoutError::Timeout) => {
                w.kill();
                Err(CallEnd::TimedOut)
            }
            Err(RecvTimeoutError::Disconnected) => Err(w.die("the worker exited before it was ready".into())),
        }
    }

    /// Runs one call, forwarding progress, within `timeout`. The worker is unusable afterwards
    /// unless the result is [`CallEnd::Answered`].
    pub fn call(&mut self, entry: &str, args: &Value, cwd: &std::path::Path, timeout: Duration, hooks: &mut Hooks<'_>) -> (CallEnd, u64) {
        let id = self.next_id;
        self.next_id += 1;
        (self.exchange(id, entry, args, cwd, timeout, hooks), id)
    }

    fn exchange(&mut self, id: u64, entry: &str, args: &Value, cwd: &std::path::Path, timeout: Duration, hooks: &mut Hooks<'_>) -> CallEnd {
        let deadline = Instant::now() + timeout;
        let request = Request { id, entry: entry.to_string(), args: args.clone(), cwd: cwd.to_string_lossy().into_owned() };
        let mut line = serde_json::to_vec(&request).expect("requests serialise");
        line.push(b'\n');
        if let Err(e) = self.stdin.write_all(&line).and_then(|_| self.stdin.flush()) {
            return self.die(format!("cannot write the request: {e}"));
        }
        loop {
            match self.lines.recv_timeout(deadline.saturating_duration_since(Instant::now()).min(STOP_POLL)) {
                Ok(line) => match serde_json::from_str::<Reply>(&line) {
                    Ok(Reply { id: rid, body: ReplyBody::Progress(p) }) if rid == id => (hooks.on_progress)(&p),
                    Ok(Reply { id: rid, body: ReplyBody::Done(outcome) }) if rid == id => return CallEnd::Answered(outcome),
                    Ok(other) => return self.die(format!("reply for request {} while waiting for {id}", other.id)),
                    Err(e) => return self.die(format!("not a protocol line ({e}): {line}")),
                },
                Err(RecvTimeoutError::Timeout) if (hooks.stop)() => {
                    self.kill();
                    return CallEnd::Cancelled;
                }
                Err(RecvTimeoutError::Timeout) if Instant::now() >= deadline => {
                    self.kill();
                    return CallEnd::TimedOut;
                }
                Err(RecvTimeoutError::Timeout) => {}
                Err(RecvTimeoutError::Disconnected) => return self.die("the worker died mid-call".into()),
            }
        }
    }

    /// The stderr written since the last call. After an answered call the worker has written
    /// [`protocol::stderr_marker`] for it, so everything the call wrote is read up to that
    /// marker; after a death, everything up to end of file.
    fn take_stderr(&mut self, answered: Option<u64>) -> Vec<u8> {
        let marker = answered.map(protocol::stderr_marker);
        let mut kept = Vec::new();
        loop {
            let chunk = match &marker {
                Some(_) => self.stderr.recv_timeout(Duration::from_secs(1)).ok(),
                None => self.stderr.try_recv().ok(),
            };
            let Some(chunk) = chunk else { break };
            kept.extend_from_slice(&chunk);
            if let Some(m) = &marker
                && let Some(at) = find(&kept, m)
            {
                kept.truncate(at);
                break;
            }
        }
        kept.truncate(STDERR_CAP);
        kept
    }

    fn alive(&mut self) -> bool {
        matches!(self.child.try_wait(), Ok(None))
    }

    fn kill(&mut self) {
        // SAFETY: killpg only sends a signal to the worker's own process group.
        unsafe {
            libc::killpg(self.child.id() as i32, libc::SIGKILL);
        }
        let _ = self.child.wait();
    }

    /// Kills the worker and reports how it ended.
    fn die(&mut self, reason: String) -> CallEnd {
        let status = match self.child.try_wait() {
            Ok(Some(s)) => Some(s),
            _ => {
                std::thread::sleep(Duration::from_millis(50));
                self.child.try_wait().ok().flatten()
            }
        };
        self.kill();
        let status = status.or_else(|| self.child.wait().ok());
        CallEnd::Crashed { exit_code: status.and_then(|s| s.code()), signal: status.and_then(|s| s.signal()), reason }
    }
}

impl Drop for Worker {
    fn drop(&mut self) {
        self.kill();
    }
}

fn find(haystack: &[u8], needle: &[u8]) -> Option<usize> {
    haystack.windows(needle.len()).position(|w| w == needle)
}

fn crashed(reason: String) -> CallEnd {
    CallEnd::Crashed { exit_code: None, signal: None, reason }
}

/// Idle warm workers per config, shared by every call in this process. Calls that overlap (MCP
/// runs several at once) each take one, so each keeps its warm imports for the next call.
fn pool() -> &'static Mutex<HashMap<Config, Vec<Worker>>> {
    static POOL: OnceLock<Mutex<HashMap<Config, Vec<Worker>>>> = OnceLock::new();
    POOL.get_or_init(Default::default)
}

/// Idle workers a fan-out asked to keep per config (see [`keep_warm`]).
static KEEP_WARM: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);

/// Keeps at least `n` idle workers per config from now on: a fan-out that runs `n` shards at
/// once reuses all of them on its next evaluation instead of restarting the extra ones.
pub fn keep_warm(n: usize) {
    KEEP_WARM.fetch_max(n, std::sync::atomic::Ordering::SeqCst);
}

/// How many idle workers a config keeps: one per core (at least two), or what [`keep_warm`]
/// asked for. Each holds a Python process with its imports; a worker beyond this is stopped
/// when its call returns.
fn max_idle() -> usize {
    let cores = std::thread::available_parallelism().map_or(2, |n| n.get().max(2));
    cores.max(KEEP_WARM.load(std::sync::atomic::Ordering::SeqCst))
}

/// Stops every idle worker for `config`: the next call starts a fresh process (a restart, as
/// the conformance suite's durable-replay property needs).
pub fn stop_idle(config: &Config) {
    let stopped = pool().lock().expect("worker pool lock").remove(config);
    drop(stopped);
}

/// An idle worker for `config` that is still alive (one killed from outside while idle is
/// dropped, not reused).
fn take_idle(config: &Config) -> Option<Worker> {
    let mut pool = pool().lock().expect("worker pool lock");
    let idle = pool.get_mut(config)?;
    while let Some(mut w) = idle.pop() {
        if w.alive() {
            return Some(w);
        }
    }
    None
}

/// Runs `entry` in a warm worker for `config` (starting one if needed) within `timeout`, which
/// covers the worker's start too.
/// How a caller watches a call: the progress the worker reports, and whether to stop it.
pub struct Hooks<'a> {
    pub on_progress: &'a mut dyn FnMut(&Progress),
    /// Polled every [`STOP_POLL`] while the call runs; when it returns true the worker is killed
    /// and the call ends [`CallEnd::Cancelled`].
    pub stop: &'a dyn Fn() -> bool,
}

pub fn call(config: &Config, entry: &str, args: &Value, cwd: &std::path::Path, timeout: Duration, hooks: &mut Hooks<'_>) -> Finished {
    let began = Instant::now();
    let warm = take_idle(config);
    let (mut worker, start) = match warm {
        Some(w) => (w, Duration::ZERO),
        None => match Worker::start(config, timeout) {
            Ok(w) => (w, began.elapsed()),
            Err(end) => return Finished { end, stderr: Vec::new(), start: began.elapsed(), elapsed: began.elapsed() },
        },
    };
    let (end, id) = worker.call(entry, args, cwd, timeout.saturating_sub(start), hooks);
    let answered = matches!(end, CallEnd::Answered(_));
    let stderr = worker.take_stderr(answered.then_some(id));
    if answered {
        let mut pool = pool().lock().expect("worker pool lock");
        let idle = pool.entry(config.clone()).or_default();
        if idle.len() < max_idle() {
            idle.push(worker);
        }
    }
    Finished { end, stderr, start, elapsed: began.elapsed() }
}

/// Stops every warm worker (they also die with this process: each is killed on drop).
pub fn shutdown() {
    pool().lock().expect("worker pool lock").clear();
}
