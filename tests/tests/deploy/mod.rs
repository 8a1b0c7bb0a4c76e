//! Shared by the deployment tests (security.rs, two_hosts.rs): the shipped Zenoh configs
//! installed into a temporary directory laid out like the robot's `/etc/omni`, test users and
//! passwords, and test certificates made by `scripts/make-test-certs.sh`.

#![allow(dead_code)] // each test file uses its own part

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::atomic::{AtomicU32, Ordering};

use omni_tests::workspace;

/// Every user of the shipped policy with its test password.
pub const USERS: [(&str, &str); 7] = [
    ("bridge", "bridge-pw-1"),
    ("planner", "planner-pw-2"),
    ("controller", "controller-pw-3"),
    ("estimator", "estimator-pw-4"),
    ("operator", "operator-pw-5"),
    ("viewer", "viewer-pw-6"),
    ("detector", "detector-pw-8"),
];

/// In the test dictionary but in no subject of the policy: may connect, may do nothing.
pub const GUEST: (&str, &str) = ("guest", "guest-pw-7");

/// The password of a test user.
pub fn password(user: &str) -> &'static str {
    USERS.iter().chain([&GUEST]).find(|(u, _)| *u == user).map(|(_, p)| *p).expect("a test user")
}

/// A directory standing in for `/etc/omni`, removed when dropped.
pub struct EtcOmni {
    pub dir: PathBuf,
}

impl EtcOmni {
    /// A fresh directory with the router's dictionary (`zenoh-users.txt`, every user of
    /// [`USERS`] and [`GUEST`]) and the shipped Zenoh configs under `zenoh/`, every `/etc/omni/` in them
    /// pointing here instead.
    pub fn new(prefix: &str) -> EtcOmni {
        static N: AtomicU32 = AtomicU32::new(0);
        let dir = workspace().join("target").join("omni-tests").join(format!(
            "{prefix}-etc-{}-{}",
            std::process::id(),
            N.fetch_add(1, Ordering::Relaxed)
        ));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(dir.join("zenoh")).expect("cannot create the test /etc/omni");
        let users: String =
            USERS.iter().chain([&GUEST]).map(|(u, p)| format!("{u}:{p}\n")).collect();
        std::fs::write(dir.join("zenoh-users.txt"), users).expect("cannot write the dictionary");
        let etc = EtcOmni { dir };
        for name in
            ["robot.json5", "robot-tls.json5", "laptop.json5", "laptop-tls.json5", "local.json5"]
        {
            let text = std::fs::read_to_string(shipped(name))
                .unwrap_or_else(|e| panic!("cannot read configs/zenoh/{name}: {e}"));
            let text = text.replace("/etc/omni/", &format!("{}/", etc.dir.display()));
            std::fs::write(etc.config(name), text).expect("cannot write a config");
        }
        etc
    }

    /// The installed copy of a shipped config, e.g. `robot.json5`.
    pub fn config(&self, name: &str) -> PathBuf {
        self.dir.join("zenoh").join(name)
    }

    /// The router's dictionary, which also serves as every client's credentials file.
    pub fn users(&self) -> PathBuf {
        self.dir.join("zenoh-users.txt")
    }

    /// A credentials file with one line, e.g. a wrong password.
    pub fn credentials(&self, name: &str, user: &str, password: &str) -> PathBuf {
        let path = self.dir.join(name);
        std::fs::write(&path, format!("{user}:{password}\n")).expect("cannot write credentials");
        path
    }

    /// Test certificates in `tls/` (what the TLS configs point at), the robot's naming
    /// `robot_names` as well; `Err(reason)` when they cannot be made (no openssl).
    pub fn make_certs(&self, robot_names: &[&str]) -> Result<PathBuf, String> {
        make_certs(&self.dir.join("tls"), robot_names)
    }

    /// A second, unrelated CA with its own certificates: a stranger's.
    pub fn make_stranger_certs(&self) -> Result<PathBuf, String> {
        make_certs(&self.dir.join("stranger-tls"), &[])
    }
}

impl Drop for EtcOmni {
    fn drop(&mut self) {
        if !std::thread::panicking() {
            let _ = std::fs::remove_dir_all(&self.dir);
        }
    }
}

/// A shipped Zenoh config, `configs/zenoh/NAME`.
pub fn shipped(name: &str) -> PathBuf {
    workspace().join("configs").join("zenoh").join(name)
}

/// Runs `scripts/make-test-certs.sh OUT NAMES...`.
pub fn make_certs(out: &Path, robot_names: &[&str]) -> Result<PathBuf, String> {
    let openssl = Command::new("openssl").arg("version").output();
    if !matches!(openssl, Ok(ref o) if o.status.success()) {
        return Err("openssl is not installed (apt-get install openssl)".into());
    }
    let out_put = Command::new("bash")
        .arg(workspace().join("scripts").join("make-test-certs.sh"))
        .arg(out)
        .args(robot_names)
        .output()
        .map_err(|e| format!("cannot run scripts/make-test-certs.sh: {e}"))?;
    // openssl is there, so a failure is the script's fault: that is a test failure.
    assert!(
        out_put.status.success(),
        "scripts/make-test-certs.sh failed:\n{}{}",
        String::from_utf8_lossy(&out_put.stdout),
        String::from_utf8_lossy(&out_put.stderr)
    );
    Ok(out.to_owned())
}

/// Prints why a test does nothing (visibly), or fails under CI: [`omni_tests::skip`].
pub use omni_tests::skip;

/// The router as `omni router --zenoh FILE --listen ...` would open it, in this process.
pub async fn router(config: &Path, listen: &[String]) -> zenoh::Session {
    let args = omni_runtime::ZenohArgs {
        zenoh: Some(config.to_owned()),
        listen: listen.to_vec(),
        ..Default::default()
    };
    let c = omni_runtime::session::config(&args).expect("router config");
    zenoh::open(c).await.expect("the router opens")
}

/// A client as a node given `--zenoh FILE --connect ENDPOINT [--user U --credentials F]` would
/// configure it, but giving up after `give_up_ms` instead of retrying forever.
pub fn client(
    config: &Path,
    endpoint: &str,
    user: Option<&str>,
    credentials: Option<&Path>,
    give_up_ms: u32,
) -> zenoh::Config {
    let args = omni_runtime::ZenohArgs {
        zenoh: Some(config.to_owned()),
        connect: vec![endpoint.to_owned()],
        user: user.map(Into::into),
        credentials: credentials.map(Into::into),
        ..Default::default()
    };
    let mut c = omni_runtime::session::config(&args).expect("client config");
    c.insert_json5("connect/timeout_ms", &give_up_ms.to_string()).expect("timeout");
    c.insert_json5("connect/exit_on_failure", "true").expect("exit_on_failure");
    c
}
