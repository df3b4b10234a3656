//! The `shapeshifter-uftp` package's DSO (`tests/uftp/dso_peer.py`) as a child process, driven
//! one JSON command per line.

use std::io::{BufRead, BufReader, Write};
use std::process::{Child, ChildStdin, ChildStdout, Command, Stdio};
use std::time::Duration;

use heatflex::uftp::keys::PrivateKey;
use serde_json::{Value, json};

use super::{root, venv_python};

pub const AGR: &str = "agr.heatflex.test";
pub const DSO: &str = "dso.heatflex.test";

/// The package's DSO in a child process, one JSON command per line.
pub struct Peer {
    child: Child,
    stdin: ChildStdin,
    stdout: BufReader<ChildStdout>,
    /// Where the DSO takes UFTP messages.
    pub endpoint: String,
}

impl Peer {
    /// Starts the DSO; it delivers to heatflex at `agr_url`.
    pub fn start(agr_url: &str, agr_key: &PrivateKey, dso_key: &PrivateKey) -> Self {
        let mut child = Command::new(venv_python())
            .arg(root().join("tests/uftp/dso_peer.py"))
            .args(["--dso-domain", DSO, "--agr-domain", AGR])
            .args(["--dso-private-key", &dso_key.to_base64()])
            .args(["--agr-public-key", &agr_key.public().to_base64()])
            .args(["--agr-url", agr_url])
            .arg("--xsd-dir")
            .arg(root().join("uftp/xsd"))
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .spawn()
            .expect("start the DSO peer");
        let stdin = child.stdin.take().unwrap();
        let mut stdout = BufReader::new(child.stdout.take().unwrap());
        let mut line = String::new();
        stdout.read_line(&mut line).unwrap();
        let ready: Value = serde_json::from_str(&line).unwrap_or_else(|_| panic!("peer: {line}"));
        assert_eq!(ready["ready"], true, "{ready}");
        Peer {
            child,
            stdin,
            stdout,
            endpoint: ready["endpoint"].as_str().unwrap().to_owned(),
        }
    }

    /// Sends a command and waits for its answer (off the async workers: the server runs there).
    pub fn cmd(&mut self, command: Value) -> Value {
        let reply = self.try_cmd(command.clone());
        assert!(reply.get("error").is_none(), "{command} → {reply}");
        reply
    }

    /// The same, returning the peer's `{"error": …}` answer instead of failing on it.
    pub fn try_cmd(&mut self, command: Value) -> Value {
        tokio::task::block_in_place(|| {
            writeln!(self.stdin, "{command}").unwrap();
            self.stdin.flush().unwrap();
            let mut line = String::new();
            self.stdout.read_line(&mut line).unwrap();
            serde_json::from_str(&line).unwrap_or_else(|_| panic!("peer said: {line}"))
        })
    }

    /// The first message heatflex sent the peer with this type and these attributes.
    pub fn wait(&mut self, kind: &str, attrs: Value) -> Value {
        let reply = self
            .cmd(json!({"cmd": "wait", "match": {"type": kind, "attrs": attrs}, "timeout": 60}));
        assert!(
            !reply["message"].is_null(),
            "no {kind} with {attrs} reached the DSO"
        );
        reply["message"].clone()
    }
}

impl Drop for Peer {
    fn drop(&mut self) {
        let _ = writeln!(self.stdin, "{}", json!({"cmd": "stop"}));
        let _ = self.stdin.flush();
        for _ in 0..50 {
            if let Ok(Some(_)) = self.child.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(100));
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}
