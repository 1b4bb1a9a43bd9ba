//! Several hosts on one machine for the CLI's network tests: Linux network namespaces,
//! one per host, each joined to a router host by its own veth pair, and processes run
//! inside them with `ip netns exec` as a deployment would run them on separate machines.
//!
//! ```text
//!            router host (ns <tag>-router)
//!   r-sim 10.77.1.1   r-ctl 10.77.2.1   r-obs 10.77.3.1   ...
//!      |                 |                 |
//!   eth0 10.77.1.2    eth0 10.77.2.2    eth0 10.77.3.2
//!   ns <tag>-sim      ns <tag>-ctl      ns <tag>-obs
//! ```
//!
//! Namespace names carry the test's process id, so parallel runs do not meet; a
//! [`Lab`] deletes its namespaces (and with them the veth pairs) when dropped, also when
//! the test fails. A [`Proc`] has a log file (stdout and stderr) and is stopped when
//! dropped. Making namespaces needs root and `ip`: [`Lab::new`] says why it cannot and
//! the test skips.

#![allow(dead_code)] // each test uses the part it needs

use std::fs::File;
use std::io::{BufRead, BufReader, Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::mpsc::{Receiver, RecvTimeoutError, channel};
use std::time::{Duration, Instant};

/// One host beside the router: its namespace and its link to the router host.
#[derive(Debug, Clone)]
pub struct Host {
    /// Short name (`sim`, `ctl`, ...), also the veth's name on the router's side (`r-<name>`).
    pub name: String,
    /// The namespace.
    pub ns: String,
    /// This host's address (on its `eth0`).
    pub ip: String,
    /// The router host's address on the link to this host.
    pub router_ip: String,
}

impl Host {
    /// The veth end in the router's namespace: setting it down cuts this host off.
    pub fn router_side(&self) -> String {
        format!("r-{}", self.name)
    }
}

/// The router's namespace and the hosts linked to it; removed when dropped.
pub struct Lab {
    /// The router host's namespace.
    pub router_ns: String,
    /// The hosts, in the order given to [`Lab::new`].
    pub hosts: Vec<Host>,
    made: Vec<String>,
}

/// Runs `ip <args>`; its stderr in the error.
pub fn ip(args: &[&str]) -> anyhow::Result<()> {
    let out = Command::new("ip")
        .args(args)
        .stdin(Stdio::null())
        .output()
        .map_err(|e| anyhow::anyhow!("cannot run ip: {e}"))?;
    anyhow::ensure!(
        out.status.success(),
        "ip {}: {} {}",
        args.join(" "),
        out.status,
        String::from_utf8_lossy(&out.stderr).trim()
    );
    Ok(())
}

/// Whether this process runs as root (from `/proc/self/status`, no libc needed).
fn is_root() -> bool {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("Uid:"))
                .and_then(|l| l.split_whitespace().nth(2).map(|euid| euid == "0"))
        })
        .unwrap_or(false)
}

impl Lab {
    /// Namespaces `<tag><pid>-router` and `<tag><pid>-<host>` for each host name, each
    /// host linked to the router by a veth pair (`10.77.<i>.1/24` on the router's side,
    /// `.2` on the host's), loopback up everywhere. `Err(why)` when namespaces or veth
    /// pairs cannot be made here (not root, no `ip`, no netns or veth support): the
    /// caller skips. Once the namespaces exist, a later failure also ends up here, with
    /// what was made removed.
    pub fn new(tag: &str, hosts: &[&str]) -> Result<Self, String> {
        if !is_root() {
            return Err("not root: network namespaces need CAP_SYS_ADMIN".into());
        }
        if Command::new("ip")
            .arg("-V")
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .status()
            .map(|s| !s.success())
            .unwrap_or(true)
        {
            return Err("the `ip` command (iproute2) is missing".into());
        }
        if hosts.len() > 250 {
            return Err(format!("{} hosts: at most 250", hosts.len()));
        }
        let prefix = format!("{tag}{}", std::process::id());
        let mut lab = Self {
            router_ns: format!("{prefix}-router"),
            hosts: Vec::new(),
            made: Vec::new(),
        };
        let build = |lab: &mut Self| -> anyhow::Result<()> {
            ip(&["netns", "add", &lab.router_ns.clone()])?;
            lab.made.push(lab.router_ns.clone());
            ip(&["-n", &lab.router_ns.clone(), "link", "set", "lo", "up"])?;
            for (i, name) in hosts.iter().enumerate() {
                let host = Host {
                    name: (*name).to_owned(),
                    ns: format!("{prefix}-{name}"),
                    ip: format!("10.77.{}.2", i + 1),
                    router_ip: format!("10.77.{}.1", i + 1),
                };
                ip(&["netns", "add", &host.ns])?;
                lab.made.push(host.ns.clone());
                ip(&["-n", &host.ns, "link", "set", "lo", "up"])?;
                let side = host.router_side();
                ip(&[
                    "link",
                    "add",
                    &side,
                    "netns",
                    &lab.router_ns.clone(),
                    "type",
                    "veth",
                    "peer",
                    "name",
                    "eth0",
                    "netns",
                    &host.ns,
                ])?;
                let router = lab.router_ns.clone();
                ip(&[
                    "-n",
                    &router,
                    "addr",
                    "add",
                    &format!("{}/24", host.router_ip),
                    "dev",
                    &side,
                ])?;
                ip(&[
                    "-n",
                    &host.ns,
                    "addr",
                    "add",
                    &format!("{}/24", host.ip),
                    "dev",
                    "eth0",
                ])?;
                ip(&["-n", &router, "link", "set", &side, "up"])?;
                ip(&["-n", &host.ns, "link", "set", "eth0", "up"])?;
                lab.hosts.push(host);
            }
            Ok(())
        };
        match build(&mut lab) {
            Ok(()) => Ok(lab),
            Err(e) => Err(format!("cannot make the network namespaces: {e}")),
        }
    }

    /// The host named `name`.
    pub fn host(&self, name: &str) -> &Host {
        self.hosts
            .iter()
            .find(|h| h.name == name)
            .unwrap_or_else(|| panic!("no host {name:?} in the lab"))
    }

    /// Sets the router's side of `host`'s link down (`up == false`: the cable pulled)
    /// or up again.
    pub fn set_link(&self, host: &str, up: bool) -> anyhow::Result<()> {
        let side = self.host(host).router_side();
        ip(&[
            "-n",
            &self.router_ns,
            "link",
            "set",
            &side,
            if up { "up" } else { "down" },
        ])
    }
}

impl Drop for Lab {
    fn drop(&mut self) {
        for ns in self.made.iter().rev() {
            if let Err(e) = ip(&["netns", "del", ns]) {
                eprintln!("netns lab: {e}");
            }
        }
    }
}

/// A process in a namespace, its stdout and stderr in `<dir>/<name>.log`; stopped
/// (SIGINT, SIGKILL after 5 s) and reaped when dropped.
pub struct Proc {
    /// The name of its log file.
    pub name: String,
    /// Its log file.
    pub log: PathBuf,
    child: Child,
    done: Option<ExitStatus>,
}

/// The command `program args...` run in namespace `ns` (`ip netns exec`, which execs,
/// so the child's pid is the program's).
pub fn in_ns(ns: &str, program: &Path) -> Command {
    let mut c = Command::new("ip");
    c.args(["netns", "exec", ns]).arg(program);
    c
}

impl Proc {
    /// Starts `command` with stdin null, stdout and stderr into `<dir>/<name>.log`.
    pub fn spawn(mut command: Command, dir: &Path, name: &str) -> anyhow::Result<Self> {
        let log = dir.join(format!("{name}.log"));
        let file = File::create(&log)?;
        let child = command
            .stdin(Stdio::null())
            .stdout(file.try_clone()?)
            .stderr(file)
            .spawn()
            .map_err(|e| anyhow::anyhow!("cannot start {name}: {e}"))?;
        Ok(Self {
            name: name.to_owned(),
            log,
            child,
            done: None,
        })
    }

    /// Starts `command` with its stdout piped into a channel of lines (each also written
    /// to the log file), stderr into the log file, stdin piped (closing it asks the
    /// agents of this test to end).
    pub fn spawn_lines(
        mut command: Command,
        dir: &Path,
        name: &str,
    ) -> anyhow::Result<(Self, Lines)> {
        let log = dir.join(format!("{name}.log"));
        let file = File::create(&log)?;
        let mut child = command
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(file.try_clone()?)
            .spawn()
            .map_err(|e| anyhow::anyhow!("cannot start {name}: {e}"))?;
        let stdout = child
            .stdout
            .take()
            .ok_or_else(|| anyhow::anyhow!("{name}: no stdout"))?;
        let (tx, rx) = channel();
        let mut file = file;
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines() {
                let Ok(line) = line else { break };
                let _ = writeln!(file, "{line}");
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        Ok((
            Self {
                name: name.to_owned(),
                log,
                child,
                done: None,
            },
            Lines {
                rx,
                seen: Vec::new(),
            },
        ))
    }

    /// The process id.
    pub fn id(&self) -> u32 {
        self.child.id()
    }

    /// Sends `signal` (`INT`, `TERM`, `KILL`) and waits up to `timeout` for the exit.
    pub fn stop(&mut self, signal: &str, timeout: Duration) -> Option<ExitStatus> {
        if let Some(s) = self.done {
            return Some(s);
        }
        let _ = Command::new("kill")
            .args([&format!("-{signal}"), &self.child.id().to_string()])
            .stderr(Stdio::null())
            .status();
        self.wait(timeout)
    }

    /// Waits up to `timeout` for the process to end by itself.
    pub fn wait(&mut self, timeout: Duration) -> Option<ExitStatus> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(s) = self.done {
                return Some(s);
            }
            if let Ok(Some(s)) = self.child.try_wait() {
                self.done = Some(s);
                return Some(s);
            }
            if Instant::now() >= deadline {
                return None;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// Whether it is still running.
    pub fn running(&mut self) -> bool {
        self.wait(Duration::ZERO).is_none()
    }

    /// The log so far.
    pub fn log_text(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }

    /// Waits up to `timeout` until the log holds `count` lines containing `needle`;
    /// returns those lines.
    pub fn wait_log(
        &mut self,
        needle: &str,
        count: usize,
        timeout: Duration,
    ) -> anyhow::Result<Vec<String>> {
        let deadline = Instant::now() + timeout;
        loop {
            let found: Vec<String> = self
                .log_text()
                .lines()
                .filter(|l| l.contains(needle))
                .map(str::to_owned)
                .collect();
            if found.len() >= count {
                return Ok(found);
            }
            if !self.running() {
                anyhow::bail!("{} ended before printing {needle:?}", self.name);
            }
            if Instant::now() >= deadline {
                anyhow::bail!("{} did not print {needle:?} within {timeout:?}", self.name);
            }
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    /// The last `n` lines of the log.
    pub fn tail(&self, n: usize) -> String {
        let mut text = String::new();
        if let Ok(mut f) = File::open(&self.log) {
            let len = f.metadata().map(|m| m.len()).unwrap_or(0);
            let _ = f.seek(SeekFrom::Start(len.saturating_sub(64 * 1024)));
            let _ = f.read_to_string(&mut text);
        }
        let lines: Vec<&str> = text.lines().collect();
        lines[lines.len().saturating_sub(n)..].join("\n")
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if self.stop("INT", Duration::from_secs(5)).is_none() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// The lines a process printed, as they come, and every line taken so far.
pub struct Lines {
    rx: Receiver<String>,
    /// Every line received so far, in order.
    pub seen: Vec<String>,
}

impl Lines {
    /// Reads lines until `pick` returns `Some` for one (its index in `seen` and the
    /// value), or `timeout` passes, or the process's stdout closes.
    pub fn until<T>(
        &mut self,
        timeout: Duration,
        mut pick: impl FnMut(&str) -> Option<T>,
    ) -> anyhow::Result<(usize, T)> {
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.rx.recv_timeout(left) {
                Ok(line) => {
                    self.seen.push(line);
                    let i = self.seen.len() - 1;
                    if let Some(v) = pick(&self.seen[i]) {
                        return Ok((i, v));
                    }
                }
                Err(RecvTimeoutError::Timeout) => {
                    anyhow::bail!("nothing wanted within {timeout:?}")
                }
                Err(RecvTimeoutError::Disconnected) => anyhow::bail!("the stream ended"),
            }
        }
    }

    /// Takes every line that has arrived (without waiting).
    pub fn drain(&mut self) {
        while let Ok(line) = self.rx.try_recv() {
            self.seen.push(line);
        }
    }

    /// Reads lines for `period`.
    pub fn gather(&mut self, period: Duration) {
        let _ = self.until(period, |_| None::<()>);
    }
}

/// A folder of this test's own under the temp dir (logs, configs, recordings), removed
/// when dropped unless the test failed or `ZENARM_TEST_KEEP` is set (kept for a look).
pub struct Scratch {
    /// The folder.
    pub path: PathBuf,
    /// Set when the test failed: the folder is kept.
    pub keep: bool,
}

impl Scratch {
    /// A fresh `zenarm-<tag>-<pid>` folder.
    pub fn new(tag: &str) -> anyhow::Result<Self> {
        let path = std::env::temp_dir().join(format!("zenarm-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&path);
        std::fs::create_dir_all(&path)?;
        Ok(Self { path, keep: false })
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        if self.keep || std::thread::panicking() || std::env::var_os("ZENARM_TEST_KEEP").is_some() {
            eprintln!("kept {} for a look", self.path.display());
        } else {
            let _ = std::fs::remove_dir_all(&self.path);
        }
    }
}
