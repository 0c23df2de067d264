//! A `seg3d serve` process for the command's tests and the server benchmark: started on a free
//! port of 127.0.0.1, ready when it says so, its standard error kept, killed when dropped.

use std::io::{BufRead, BufReader};
use std::net::SocketAddr;
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// A running server.
pub struct Served {
    /// The process.
    pub child: Child,
    /// Where it listens.
    pub addr: SocketAddr,
    stderr: Arc<Mutex<Vec<String>>>,
}

impl Served {
    /// Starts `bin serve args --listen 127.0.0.1:0` and waits (up to 2 minutes) until it
    /// prints that it is ready.
    pub fn start(bin: &str, args: &[&str]) -> Served {
        let mut child = Command::new(bin)
            .arg("serve")
            .args(args)
            .args(["--listen", "127.0.0.1:0"])
            .env("XDG_RUNTIME_DIR", std::env::var("XDG_RUNTIME_DIR").unwrap_or_else(|_| "/tmp/seg3d-xdg".into()))
            .stderr(Stdio::piped())
            .spawn()
            .expect("seg3d serve starts");
        let stderr = Arc::new(Mutex::new(Vec::new()));
        let (lines, pipe) = (stderr.clone(), child.stderr.take().expect("piped"));
        std::thread::spawn(move || {
            for line in BufReader::new(pipe).lines().map_while(Result::ok) {
                lines.lock().unwrap().push(line);
            }
        });
        let t0 = Instant::now();
        loop {
            let addr = {
                let lines = stderr.lock().unwrap();
                let addr: Option<SocketAddr> =
                    lines.iter().find_map(|l| l.split("listening on http://").nth(1)?.split(' ').next()?.parse().ok());
                addr.filter(|_| lines.iter().any(|l| l == "seg3d serve: ready"))
            };
            if let Some(addr) = addr {
                return Served { child, addr, stderr };
            }
            if let Some(status) = child.try_wait().unwrap() {
                panic!("seg3d serve exited ({status}): {:?}", stderr.lock().unwrap());
            }
            assert!(t0.elapsed() < Duration::from_secs(120), "not ready in 120 s: {:?}", stderr.lock().unwrap());
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// Its resident memory, KiB.
    pub fn rss_kib(&self) -> u64 {
        let status = std::fs::read_to_string(format!("/proc/{}/status", self.child.id())).expect("a Linux /proc");
        let line = status.lines().find(|l| l.starts_with("VmRSS:")).expect("VmRSS");
        line.split_whitespace().nth(1).and_then(|n| n.parse().ok()).expect("VmRSS in kB")
    }

    /// What it printed on standard error so far.
    pub fn stderr(&self) -> String {
        self.stderr.lock().unwrap().join("\n")
    }
}

impl Drop for Served {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}
