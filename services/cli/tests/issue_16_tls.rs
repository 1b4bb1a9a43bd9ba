//! Issue 16, item 4: the passwords and everything else travelled in clear. The build had
//! TCP links only, so the access-controlled router's traffic (the user name and the
//! password's challenge response, every command and state) crossed the network as it
//! was, and anyone on the path could read it, or relay the login and act as that user.
//!
//! Expected: `config/zenoh/tls-router.json5` runs the same access control over mutual
//! TLS, and a client's role is the common name of its certificate. With certificates made
//! at test time (a CA, the router's for 127.0.0.1, one per role), over real processes
//! (the router, the sim) on `tls/127.0.0.1:<port the OS picks>`:
//! - the sim, logged in by its certificate, publishes, and a viewer sees `sim/state`;
//!   the operator may Pause the sim and an obstacle client may not, as in the ACL;
//! - a valid certificate of the right CA with no role's name gets nothing;
//! - a client without the CA, without a certificate, or with a certificate of another
//!   CA cannot connect, and neither can a plain `tcp/` client on the TLS port;
//! - on the wire (a relay between a client and the router records the bytes) a put's
//!   payload and the client's name are visible over the TCP ACL router and are not over
//!   the TLS one;
//! - the TLS router keeps acl-router.json5's rules and policies, word for word;
//! - the certificates `config/zenoh/make-certs.sh` makes with openssl (the README's way
//!   to make real ones) work with the shipped configs.
//! - two clients flooding each other both ways through the TLS router lose nothing and
//!   keep their sessions (Zenoh's TLS link, patched in `services/vendor/zenoh-link-tls`).

#[path = "common/tls.rs"]
mod tls;

use std::io::{BufRead, BufReader, Read, Write};
use std::net::{TcpListener, TcpStream};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use tls::{Ca, CertDir};
use zenarm_messages::{ControlReply, ControlRequest, JointState, keys};
use zenarm_tests::Inbox;
use zenoh::Wait;

const ROBOT: &str = "panda";
const ROLES: [&str; 4] = ["sim", "viewer", "operator", "obstacles"];

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn zenarm() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_zenarm"));
    c.current_dir(root()); // the TCP ACL router's dictionary path is relative to it
    c
}

/// A child process stopped (SIGINT, then SIGKILL after 5 s) and reaped when dropped.
struct Process(Child);

impl Drop for Process {
    fn drop(&mut self) {
        let _ = Command::new("kill")
            .args(["-INT", &self.0.id().to_string()])
            .status();
        let deadline = Instant::now() + Duration::from_secs(5);
        while Instant::now() < deadline {
            if let Ok(Some(_)) = self.0.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// `zenarm router --zenoh-config <config> --listen <listen>`; returns it and the locator
/// it printed.
fn start_router(config: &Path, listen: &str) -> anyhow::Result<(Process, String)> {
    let mut child = zenarm()
        .args(["router", "--zenoh-config"])
        .arg(config)
        .args(["--listen", listen])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()?;
    let stdout = child.stdout.take();
    let router = Process(child);
    let mut line = String::new();
    BufReader::new(stdout.ok_or_else(|| anyhow::anyhow!("router stdout"))?).read_line(&mut line)?;
    let endpoint = line
        .trim()
        .strip_prefix("listening on ")
        .ok_or_else(|| anyhow::anyhow!("router said {line:?}"))?
        .to_owned();
    Ok((router, endpoint))
}

/// The config file `path` connecting to `endpoint`.
fn client_config(path: &Path, endpoint: &str) -> anyhow::Result<zenoh::Config> {
    let mut config =
        zenoh::Config::from_file(path).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    set(&mut config, "connect/endpoints", &format!("[{endpoint:?}]"))?;
    Ok(config)
}

fn set(config: &mut zenoh::Config, key: &str, value: &str) -> anyhow::Result<()> {
    config
        .insert_json5(key, value)
        .map_err(|e| anyhow::anyhow!("{key} = {value}: {e}"))
}

/// A session logged in by the certificate of `role` (the shipped
/// `tls-client-<role>.json5`, its `certs/` in `certs`).
fn login(certs: &CertDir, role: &str, endpoint: &str) -> anyhow::Result<zenoh::Session> {
    let file = certs.config(&root(), &format!("tls-client-{role}.json5"))?;
    zenarm_runtime::open(client_config(&file, endpoint)?)
}

/// How many good replies a query on `sim/snapshot` gets (a denied query is closed at
/// once without one).
fn snapshot_replies(session: &zenoh::Session) -> anyhow::Result<usize> {
    let replies = session
        .get(keys::snapshot(ROBOT)?)
        .timeout(Duration::from_secs(5))
        .wait()
        .map_err(|e| anyhow::anyhow!("get: {e}"))?;
    let mut good = 0;
    // Bounded: the query's own timeout closes the channel; 10 s is a backstop.
    while let Ok(Some(reply)) = replies.recv_timeout(Duration::from_secs(10)) {
        good += usize::from(reply.result().is_ok());
    }
    Ok(good)
}

/// Makes `config` present `<file>.pem` and `<file>-key.pem` of `certs`.
fn with_certificate(config: &mut zenoh::Config, certs: &CertDir, file: &str) -> anyhow::Result<()> {
    for (key, name) in [
        ("connect_certificate", format!("{file}.pem")),
        ("connect_private_key", format!("{file}-key.pem")),
    ] {
        let path = certs.path.join(name).display().to_string();
        set(
            config,
            &format!("transport/link/tls/{key}"),
            &format!("{path:?}"),
        )?;
    }
    Ok(())
}

/// The port of a locator such as `tls/127.0.0.1:40123`.
fn port(locator: &str) -> anyhow::Result<u16> {
    let (_, port) = locator
        .rsplit_once(':')
        .ok_or_else(|| anyhow::anyhow!("no port in {locator}"))?;
    Ok(port.parse()?)
}

/// A reply to a control request, or why there was none (a denied query is closed
/// without a reply).
fn pause(session: &zenoh::Session) -> Result<ControlReply, String> {
    zenarm_tests::control(session, ROBOT, &ControlRequest::Pause).map_err(|e| e.to_string())
}

#[test]
fn the_tls_router_names_roles_by_certificate_and_refuses_the_rest() -> anyhow::Result<()> {
    let certs = CertDir::new("roles", &ROLES)?;
    // A certificate of the right CA for a name that is no role, and a "viewer" of another CA.
    certs.add_client("intruder", &certs.ca, "intruder")?;
    let rogue = Ca::new("not the zenarm CA")?;
    certs.add_client("rogue-viewer", &rogue, "viewer")?;
    let rogue_ca = certs.write("rogue-ca.pem", &rogue.cert_pem)?;

    let router_file = certs.config(&root(), "tls-router.json5")?;
    let (_router, endpoint) = start_router(&router_file, "tls/127.0.0.1:0")?;
    assert!(endpoint.starts_with("tls/127.0.0.1:"), "{endpoint}");
    let sim_file = certs.config(&root(), "tls-client-sim.json5")?;
    let _sim = Process(
        zenarm()
            .args(["up", "--only", "sim", "--zenoh-config"])
            .arg(&sim_file)
            .args(["--connect", &endpoint])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()?,
    );
    let mut holes: Vec<String> = Vec::new();

    // Data flows: the sim's states reach a viewer, both over TLS under their roles.
    let viewer = login(&certs, "viewer", &endpoint)?;
    let states: Inbox<JointState> = Inbox::new(&viewer, &keys::state(ROBOT)?)?;
    zenarm_tests::wait_alive(&viewer, ROBOT, "sim", Duration::from_secs(20))?;
    if let Err(e) = states.next(Duration::from_secs(10)) {
        holes.push(format!("the viewer saw no sim/state: {e}"));
    }

    // The ACL reads the role from the certificate: the operator may Pause and Resume,
    // an obstacle client may not (its query is closed without a reply).
    let operator = login(&certs, "operator", &endpoint)?;
    match pause(&operator) {
        Ok(ControlReply::Done { .. }) => {}
        other => holes.push(format!("the operator's Pause: {other:?} (wanted Done)")),
    }
    match zenarm_tests::control(&operator, ROBOT, &ControlRequest::Resume) {
        Ok(ControlReply::Done { .. }) => {}
        other => holes.push(format!("the operator's Resume: {other:?} (wanted Done)")),
    }
    let obstacles = login(&certs, "obstacles", &endpoint)?;
    if let Ok(reply) = pause(&obstacles) {
        holes.push(format!(
            "the obstacle client's Pause was answered {reply:?}"
        ));
    }
    // The sim ticks on: neither the refused Pause nor anything else stopped it.
    states.drain();
    if let Err(e) = states.next(Duration::from_secs(10)) {
        holes.push(format!(
            "after the obstacle client's Pause, no sim/state: {e}"
        ));
    }

    // A valid certificate whose name is no role connects (TLS accepts it) and gets
    // nothing: not even the world snapshot every role may read (the viewer gets it), nor
    // the sim's states.
    if snapshot_replies(&viewer)? != 1 {
        holes.push("the viewer got no world snapshot".into());
    }
    let viewer_file = certs.config(&root(), "tls-client-viewer.json5")?;
    let mut intruder = client_config(&viewer_file, &endpoint)?;
    with_certificate(&mut intruder, &certs, "intruder")?;
    match zenarm_runtime::open(intruder) {
        Ok(intruder) => {
            if snapshot_replies(&intruder)? != 0 {
                holes.push("the intruder got a world snapshot".into());
            }
            let intruder_states: Inbox<JointState> = Inbox::new(&intruder, &keys::state(ROBOT)?)?;
            if intruder_states.next(Duration::from_secs(1)).is_ok() {
                holes.push("the intruder received sim/state".into());
            }
        }
        Err(e) => holes.push(format!(
            "a certificate of the right CA with no role should still connect: {e}"
        )),
    }

    // Who may not connect at all.
    let refused =
        |what: &str, config: anyhow::Result<zenoh::Config>, holes: &mut Vec<String>| match config
            .and_then(zenarm_runtime::open)
        {
            Ok(_) => holes.push(format!("{what} connected")),
            Err(e) => eprintln!("{what}: refused ({e})"),
        };
    // Without the CA: it trusts only the public web roots (zenoh's default), not the
    // router's certificate.
    let mut no_ca = client_config(&viewer_file, &endpoint)?;
    set(&mut no_ca, "transport/link/tls/root_ca_certificate", "null")?;
    refused("a client without the CA", Ok(no_ca), &mut holes);
    // Trusting another CA only.
    let mut other_ca = client_config(&viewer_file, &endpoint)?;
    set(
        &mut other_ca,
        "transport/link/tls/root_ca_certificate",
        &format!("{:?}", rogue_ca.display().to_string()),
    )?;
    refused("a client trusting another CA", Ok(other_ca), &mut holes);
    // With the CA but no certificate of its own (server-side TLS only).
    let mut no_cert = client_config(&viewer_file, &endpoint)?;
    set(&mut no_cert, "transport/link/tls/enable_mtls", "false")?;
    refused("a client without a certificate", Ok(no_cert), &mut holes);
    // With a certificate named "viewer" but signed by another CA.
    let mut wrong_cert = client_config(&viewer_file, &endpoint)?;
    with_certificate(&mut wrong_cert, &certs, "rogue-viewer")?;
    refused(
        "a client with a viewer certificate of another CA",
        Ok(wrong_cert),
        &mut holes,
    );
    // Plain TCP on the TLS port: with the viewer's certificate config, and anonymously.
    let tcp = format!("tcp/127.0.0.1:{}", port(&endpoint)?);
    refused(
        "a tcp/ client on the TLS port",
        client_config(&viewer_file, &tcp),
        &mut holes,
    );
    refused(
        "an anonymous tcp/ client on the TLS port",
        zenarm_runtime::loopback_config("client", &[], &[&tcp]),
        &mut holes,
    );

    // The sim is still there for the roles that may see it.
    states.drain();
    if let Err(e) = states.next(Duration::from_secs(10)) {
        holes.push(format!("at the end, no sim/state: {e}"));
    }

    assert!(
        holes.is_empty(),
        "{} TLS holes:\n  {}",
        holes.len(),
        holes.join("\n  ")
    );
    Ok(())
}

/// A TCP relay on loopback between clients and `upstream`, recording every byte either
/// way (at most 16 MiB) until dropped.
struct Relay {
    port: u16,
    bytes: Arc<Mutex<Vec<u8>>>,
    stop: Arc<AtomicBool>,
}

impl Relay {
    fn new(upstream: u16) -> anyhow::Result<Self> {
        let listener = TcpListener::bind("127.0.0.1:0")?;
        listener.set_nonblocking(true)?;
        let relay = Self {
            port: listener.local_addr()?.port(),
            bytes: Arc::new(Mutex::new(Vec::new())),
            stop: Arc::new(AtomicBool::new(false)),
        };
        let (bytes, stop) = (relay.bytes.clone(), relay.stop.clone());
        std::thread::spawn(move || {
            while !stop.load(Ordering::Relaxed) {
                match listener.accept() {
                    Ok((client, _)) => {
                        let Ok(server) = TcpStream::connect(("127.0.0.1", upstream)) else {
                            continue;
                        };
                        let _ = client.set_nonblocking(false);
                        for (from, to) in [
                            (client.try_clone(), server.try_clone()),
                            (server.try_clone(), client.try_clone()),
                        ] {
                            if let (Ok(from), Ok(to)) = (from, to) {
                                let (bytes, stop) = (bytes.clone(), stop.clone());
                                std::thread::spawn(move || copy(from, to, &bytes, &stop));
                            }
                        }
                    }
                    Err(_) => std::thread::sleep(Duration::from_millis(10)),
                }
            }
        });
        Ok(relay)
    }

    fn seen(&self, needle: &[u8]) -> bool {
        self.find(needle).is_some()
    }

    /// Where `needle` first occurs in the recording.
    fn find(&self, needle: &[u8]) -> Option<usize> {
        let bytes = self.bytes.lock().map(|b| b.clone()).unwrap_or_default();
        bytes.windows(needle.len()).position(|w| w == needle)
    }

    fn len(&self) -> usize {
        self.bytes.lock().map(|b| b.len()).unwrap_or(0)
    }
}

impl Drop for Relay {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
    }
}

/// Copies `from` to `to`, recording, until either side closes or the relay stops.
fn copy(mut from: TcpStream, mut to: TcpStream, bytes: &Mutex<Vec<u8>>, stop: &AtomicBool) {
    let _ = from.set_read_timeout(Some(Duration::from_millis(100)));
    let mut buf = [0u8; 16 * 1024];
    while !stop.load(Ordering::Relaxed) {
        match from.read(&mut buf) {
            Ok(0) => break,
            Ok(n) => {
                if let Ok(mut b) = bytes.lock()
                    && b.len() < 16 << 20
                {
                    b.extend_from_slice(&buf[..n]);
                }
                if to.write_all(&buf[..n]).is_err() {
                    break;
                }
            }
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) => {}
            Err(_) => break,
        }
    }
    let _ = to.shutdown(std::net::Shutdown::Both);
}

/// Puts `marker` on an obstacle key from `sender` and waits until `watcher` has it, so
/// the put has crossed the relay.
fn put_and_see(
    sender: &zenoh::Session,
    watcher: &zenoh::Session,
    marker: &[u8],
) -> anyhow::Result<()> {
    let key = keys::obstacle(ROBOT, "wire-test")?;
    let seen = watcher
        .declare_subscriber(key.clone())
        .with(zenoh::handlers::FifoChannel::new(100))
        .wait()
        .map_err(|e| anyhow::anyhow!("subscribe: {e}"))?;
    let deadline = Instant::now() + Duration::from_secs(10);
    while Instant::now() < deadline {
        zenarm_tests::put(sender, &key, marker.to_vec())?;
        if let Ok(Some(sample)) = seen.recv_timeout(Duration::from_millis(200))
            && sample.payload().to_bytes().as_ref() == marker
        {
            return Ok(());
        }
    }
    anyhow::bail!("the watcher never saw the put")
}

#[test]
fn tls_hides_on_the_wire_what_tcp_shows() -> anyhow::Result<()> {
    let marker = format!("zenarm-wire-marker-{}", std::process::id()).into_bytes();

    // The TCP ACL router (acl-router.json5), an obstacle client through the relay.
    let tcp_router_file = root().join("config/zenoh/acl-router.json5");
    let (_tcp_router, tcp_endpoint) = start_router(&tcp_router_file, "tcp/127.0.0.1:0")?;
    let relay = Relay::new(port(&tcp_endpoint)?)?;
    let acl_client = |role: &str, endpoint: &str| {
        client_config(
            &root().join(format!("config/zenoh/acl-client-{role}.json5")),
            endpoint,
        )
        .and_then(zenarm_runtime::open)
    };
    let watcher = acl_client("viewer", &tcp_endpoint)?;
    let sender = acl_client("obstacles", &format!("tcp/127.0.0.1:{}", relay.port))?;
    put_and_see(&sender, &watcher, &marker)?;
    // What anyone on the path reads: the payload, and who logs in.
    assert!(
        relay.seen(&marker),
        "the put's payload is not on the TCP wire"
    );
    // The user name comes in the login, before any key expression (which would hold
    // "obstacles" too).
    let user = relay.find(b"obstacles");
    let first_key = relay.find(b"zenarm/");
    assert!(
        matches!((user, first_key), (Some(u), Some(k)) if u < k),
        "the user name is not in the TCP login: at {user:?}, first key at {first_key:?}"
    );
    drop((sender, watcher));

    // The same over the TLS router.
    let certs = CertDir::new("wire", &["viewer", "obstacles"])?;
    let tls_router_file = certs.config(&root(), "tls-router.json5")?;
    let (_tls_router, tls_endpoint) = start_router(&tls_router_file, "tls/127.0.0.1:0")?;
    let relay = Relay::new(port(&tls_endpoint)?)?;
    let watcher = login(&certs, "viewer", &tls_endpoint)?;
    let sender = login(
        &certs,
        "obstacles",
        &format!("tls/127.0.0.1:{}", relay.port),
    )?;
    put_and_see(&sender, &watcher, &marker)?;
    assert!(
        relay.len() > 1000,
        "little crossed the relay: {}",
        relay.len()
    );
    assert!(!relay.seen(&marker), "the put's payload is on the TLS wire");
    assert!(
        !relay.seen(b"obstacles") && !relay.seen(b"zenarm/"),
        "the client's name or a key expression is on the TLS wire"
    );
    Ok(())
}

#[test]
fn the_tls_router_keeps_the_acl_rules() -> anyhow::Result<()> {
    let load = |name: &str| {
        zenoh::Config::from_file(root().join("config/zenoh").join(name))
            .map_err(|e| anyhow::anyhow!("{name}: {e}"))
    };
    let (tcp, tls) = (load("acl-router.json5")?, load("tls-router.json5")?);
    let json = |c: &zenoh::Config, key: &str| -> anyhow::Result<serde_json::Value> {
        let text = c.get_json(key).map_err(|e| anyhow::anyhow!("{key}: {e}"))?;
        Ok(serde_json::from_str(&text)?)
    };
    for key in [
        "access_control/enabled",
        "access_control/default_permission",
        "access_control/rules",
        "access_control/policies",
    ] {
        assert_eq!(json(&tcp, key)?, json(&tls, key)?, "{key} differs");
    }
    // The same subjects, named by certificate on TLS links instead of by user name.
    let subjects = |c: &zenoh::Config, field: &str| -> anyhow::Result<Vec<(String, String)>> {
        let all = json(c, "access_control/subjects")?;
        let mut out = Vec::new();
        for s in all.as_array().into_iter().flatten() {
            let id = s["id"].as_str().unwrap_or_default().to_owned();
            let names = s[field].as_array().cloned().unwrap_or_default();
            anyhow::ensure!(names.len() == 1, "subject {id}: {field} {names:?}");
            out.push((id, names[0].as_str().unwrap_or_default().to_owned()));
        }
        Ok(out)
    };
    let by_user = subjects(&tcp, "usernames")?;
    let by_cert = subjects(&tls, "cert_common_names")?;
    assert_eq!(by_user, by_cert);
    assert!(by_cert.iter().all(|(id, cn)| id == cn), "{by_cert:?}");
    let tls_subjects = json(&tls, "access_control/subjects")?;
    for s in tls_subjects.as_array().into_iter().flatten() {
        assert_eq!(s["link_protocols"], serde_json::json!(["tls"]), "{s}");
        assert!(s["usernames"].is_null(), "{s}");
    }
    assert_eq!(
        json(&tls, "transport/link/protocols")?,
        serde_json::json!(["tls"])
    );
    assert_eq!(
        json(&tls, "transport/link/tls/enable_mtls")?,
        serde_json::json!(true)
    );
    Ok(())
}

#[test]
fn the_certificates_of_make_certs_sh_work() -> anyhow::Result<()> {
    if Command::new("openssl").arg("version").output().is_err() {
        eprintln!("openssl is not installed: make-certs.sh cannot run, skipped");
        return Ok(());
    }
    let scratch = CertDir::new("script", &[])?;
    let certs = scratch.path.join("openssl");
    let made = Command::new("sh")
        .arg(root().join("config/zenoh/make-certs.sh"))
        .arg(&certs)
        .env("ROLES", "sim viewer")
        .output()?;
    assert!(made.status.success(), "make-certs.sh: {made:?}");
    for file in [
        "ca.pem",
        "router.pem",
        "router-key.pem",
        "sim.pem",
        "viewer-key.pem",
    ] {
        assert!(certs.join(file).is_file(), "make-certs.sh made no {file}");
    }
    let router_file = scratch.config_for(&root(), "tls-router.json5", &certs)?;
    let (_router, endpoint) = start_router(&router_file, "tls/127.0.0.1:0")?;
    let open = |role: &str| {
        let file = scratch.config_for(&root(), &format!("tls-client-{role}.json5"), &certs)?;
        zenarm_runtime::open(client_config(&file, &endpoint)?)
    };
    let (sim, viewer) = (open("sim")?, open("viewer")?);
    // The sim's role (its certificate's CN) may put on sim/state; the viewer sees it.
    let key = keys::state(ROBOT)?;
    let seen = viewer
        .declare_subscriber(key.clone())
        .with(zenoh::handlers::FifoChannel::new(100))
        .wait()
        .map_err(|e| anyhow::anyhow!("subscribe: {e}"))?;
    let deadline = Instant::now() + Duration::from_secs(10);
    loop {
        anyhow::ensure!(
            Instant::now() < deadline,
            "the viewer never saw the sim's put"
        );
        zenarm_tests::put(&sim, &key, b"from the sim".to_vec())?;
        if let Ok(Some(_)) = seen.recv_timeout(Duration::from_millis(200)) {
            break;
        }
    }
    // The shipped CA only: the test's own (rcgen) CA is not trusted by this router.
    let mut stranger = client_config(
        &scratch.config(&root(), "tls-client-viewer.json5")?,
        &endpoint,
    )?;
    scratch.add_client("viewer", &scratch.ca, "viewer")?;
    set(
        &mut stranger,
        "transport/link/tls/root_ca_certificate",
        &format!("{:?}", certs.join("ca.pem").display().to_string()),
    )?;
    assert!(
        zenarm_runtime::open(stranger).is_err(),
        "a viewer certificate of another CA connected"
    );
    Ok(())
}

/// Zenoh 1.10.2's TLS link let its reading and its writing task use one rustls
/// connection at once (eclipse-zenoh/zenoh#2557, patched in `services/vendor/zenoh-link-tls`):
/// while a read decrypts, rustls holds the connection's state taken out, so a write at
/// that moment failed ("handshake not complete") and Zenoh closed the link, or read the
/// state torn and crashed the process (SIGILL in `tx-0`, seen in `issue_16_netns`).
/// Here two clients of the TLS router, the sim's role and the controller's, flood each
/// other both ways at once (`Block`: nothing is dropped while the links hold): every
/// message arrives, and neither client's liveliness token ever goes (its session is
/// never replaced).
#[test]
fn a_two_way_flood_over_tls_loses_nothing() -> anyhow::Result<()> {
    use std::sync::atomic::AtomicU64;
    use zenoh::qos::CongestionControl;
    use zenoh::sample::SampleKind;

    const MESSAGES: u64 = 20_000;
    const PAYLOAD: usize = 1_000;
    let certs = CertDir::new("flood", &["sim", "reactive"])?;
    let router_file = certs.config(&root(), "tls-router.json5")?;
    let (_router, endpoint) = start_router(&router_file, "tls/127.0.0.1:0")?;
    let sim = login(&certs, "sim", &endpoint)?;
    let controller = login(&certs, "reactive", &endpoint)?;
    let counted = |session: &zenoh::Session, key: String| -> anyhow::Result<_> {
        let count = Arc::new(AtomicU64::new(0));
        let seen = count.clone();
        let subscriber = session
            .declare_subscriber(key)
            .callback(move |_| {
                seen.fetch_add(1, Ordering::Relaxed);
            })
            .wait()
            .map_err(|e| anyhow::anyhow!("subscribe: {e}"))?;
        Ok((subscriber, count))
    };
    // Each side's token, and how often the other side saw one go.
    let gone = Arc::new(AtomicU64::new(0));
    let mut watchers = Vec::new();
    let mut tokens = Vec::new();
    for (session, mine, theirs) in [(&sim, "sim", "reactive"), (&controller, "reactive", "sim")] {
        tokens.push(
            session
                .liveliness()
                .declare_token(keys::alive(ROBOT, mine)?)
                .wait()
                .map_err(|e| anyhow::anyhow!("token: {e}"))?,
        );
        let gone = gone.clone();
        watchers.push(
            session
                .liveliness()
                .declare_subscriber(keys::alive(ROBOT, theirs)?)
                .callback(move |s| {
                    if s.kind() == SampleKind::Delete {
                        gone.fetch_add(1, Ordering::Relaxed);
                    }
                })
                .wait()
                .map_err(|e| anyhow::anyhow!("liveliness: {e}"))?,
        );
    }
    let (_to_sim, at_sim) = counted(&sim, keys::cmd(ROBOT, "reactive")?)?;
    let (_to_controller, at_controller) = counted(&controller, keys::state(ROBOT)?)?;
    let states = sim
        .declare_publisher(keys::state(ROBOT)?)
        .congestion_control(CongestionControl::Block)
        .wait()
        .map_err(|e| anyhow::anyhow!("publisher: {e}"))?;
    let commands = controller
        .declare_publisher(keys::cmd(ROBOT, "reactive")?)
        .congestion_control(CongestionControl::Block)
        .wait()
        .map_err(|e| anyhow::anyhow!("publisher: {e}"))?;
    zenarm_runtime::wait_matched(&states, Duration::from_secs(10))?;
    zenarm_runtime::wait_matched(&commands, Duration::from_secs(10))?;

    // Both floods at once, each on a thread of its own; a flood stuck in a put (a link
    // that broke under it) fails the test at the deadline instead of holding it.
    let (done, finished) = std::sync::mpsc::channel::<anyhow::Result<()>>();
    for publisher in [states, commands] {
        let done = done.clone();
        std::thread::spawn(move || {
            let sent = (0..MESSAGES).try_for_each(|i| {
                let mut payload = vec![0u8; PAYLOAD];
                payload[..8].copy_from_slice(&i.to_le_bytes());
                publisher
                    .put(payload)
                    .wait()
                    .map_err(|e| anyhow::anyhow!("put {i}: {e}"))
            });
            let _ = done.send(sent);
        });
    }
    let deadline = Instant::now() + Duration::from_secs(60);
    for _ in 0..2 {
        finished
            .recv_timeout(deadline.saturating_duration_since(Instant::now()))
            .map_err(|_| {
                anyhow::anyhow!(
                    "a flood was still putting after 60 s ({} and {} of {MESSAGES} arrived)",
                    at_sim.load(Ordering::Relaxed),
                    at_controller.load(Ordering::Relaxed)
                )
            })??;
    }
    // Everything sent is on its way: wait (bounded) until it has all arrived.
    let deadline = Instant::now() + Duration::from_secs(30);
    while (at_sim.load(Ordering::Relaxed) < MESSAGES
        || at_controller.load(Ordering::Relaxed) < MESSAGES)
        && Instant::now() < deadline
    {
        std::thread::sleep(Duration::from_millis(20));
    }
    let (to_sim, to_controller) = (
        at_sim.load(Ordering::Relaxed),
        at_controller.load(Ordering::Relaxed),
    );
    assert_eq!(
        (to_sim, to_controller, gone.load(Ordering::Relaxed)),
        (MESSAGES, MESSAGES, 0),
        "messages that arrived each way (of {MESSAGES}), and tokens seen going"
    );
    drop(tokens);
    Ok(())
}
