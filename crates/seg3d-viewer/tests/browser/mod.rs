//! Headless Chromium driven over the DevTools protocol on a pipe
//! (`--remote-debugging-pipe`: commands in on fd 3, replies out on fd 4,
//! each a JSON message ended by a NUL byte), so that a test can load a page
//! at an exact viewport size, read its DOM, click, and take screenshots.

use std::io::{BufRead, BufReader, Write};
use std::os::fd::{AsRawFd, RawFd};
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use base64::Engine;
use serde_json::{Value, json};

/// Longest a browser may live: a guard against a hung browser (a run takes
/// seconds), not a speed test.
const LIFETIME: Duration = Duration::from_secs(300);

/// The Chromium binary: `$SEG3D_CHROMIUM`, else `chromium`,
/// `chromium-browser`, `google-chrome` or `google-chrome-stable` on PATH.
/// `None`, loudly, when `SEG3D_SKIP_BROWSER=1`; a test failure telling how
/// to install it when there is none.
pub fn chromium(test: &str) -> Option<PathBuf> {
    if std::env::var("SEG3D_SKIP_BROWSER").is_ok_and(|v| v == "1") {
        eprintln!("\n!!! {test}: SKIPPED because SEG3D_SKIP_BROWSER=1 !!!\n");
        return None;
    }
    if let Some(p) = std::env::var_os("SEG3D_CHROMIUM") {
        return Some(PathBuf::from(p));
    }
    let path = std::env::var_os("PATH").unwrap_or_default();
    let found = ["chromium", "chromium-browser", "google-chrome", "google-chrome-stable"]
        .iter()
        .flat_map(|name| std::env::split_paths(&path).map(move |dir| dir.join(name)))
        .find(|p| p.is_file());
    match found {
        Some(p) => Some(p),
        None => panic!(
            "{test}: headless Chromium is needed to test viewer.html and none is on PATH \
             (chromium, chromium-browser, google-chrome). Install it with `apt-get install -y chromium` \
             (Debian/Ubuntu), or set SEG3D_CHROMIUM to a Chrome/Chromium binary; SEG3D_SKIP_BROWSER=1 skips this test."
        ),
    }
}

/// One browser with one page.
pub struct Browser {
    child: Child,
    to: std::io::PipeWriter,
    from: BufReader<std::io::PipeReader>,
    next_id: u64,
    session: String,
    done: Arc<AtomicBool>,
    /// Console messages and exceptions the browser reported, as `level: text`.
    pub log: Vec<String>,
    _profile: tempfile::TempDir,
}

/// Moves `fd` to `to` in the child (before exec), clearing close-on-exec.
fn move_fd(fd: RawFd, to: RawFd) -> std::io::Result<()> {
    // SAFETY: dup2 and fcntl are async-signal-safe and touch only the given descriptors.
    if unsafe { libc::dup2(fd, to) } < 0 {
        return Err(std::io::Error::last_os_error());
    }
    Ok(())
}

impl Browser {
    /// Starts headless Chromium with a `width` x `height` viewport.
    ///
    /// Software WebGL (SwiftShader through ANGLE), no sandbox (tests may run
    /// as root), no GPU, every host name unresolvable, no background
    /// traffic, a fresh profile.
    pub fn launch(bin: &Path, width: u32, height: u32) -> Browser {
        let profile = tempfile::tempdir().unwrap();
        let (cmd_read, cmd_write) = std::io::pipe().unwrap();
        let (reply_read, reply_write) = std::io::pipe().unwrap();
        let (cr, rw) = (cmd_read.as_raw_fd(), reply_write.as_raw_fd());
        let mut command = Command::new(bin);
        command
            .args([
                "--headless",
                "--no-sandbox",
                "--disable-gpu",
                "--use-angle=swiftshader",
                "--enable-unsafe-swiftshader",
                "--disable-background-networking",
                "--disable-component-update",
                "--disable-sync",
                "--disable-extensions",
                "--no-first-run",
                "--no-default-browser-check",
                "--host-resolver-rules=MAP * ~NOTFOUND",
                "--hide-scrollbars",
                "--remote-debugging-pipe",
            ])
            .arg(format!("--user-data-dir={}", profile.path().display()))
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::null());
        // SAFETY: the closure runs between fork and exec and only duplicates
        // descriptors: first above 10 (either may already be 3 or 4), then onto 3 and 4.
        unsafe {
            command.pre_exec(move || {
                let (a, b) = (libc::fcntl(cr, libc::F_DUPFD, 10), libc::fcntl(rw, libc::F_DUPFD, 10));
                if a < 0 || b < 0 {
                    return Err(std::io::Error::last_os_error());
                }
                move_fd(a, 3)?;
                move_fd(b, 4)
            });
        }
        let child = command.spawn().unwrap_or_else(|e| panic!("cannot start {}: {e}", bin.display()));
        drop((cmd_read, reply_write));
        let done = Arc::new(AtomicBool::new(false));
        let (pid, flag) = (child.id() as libc::pid_t, done.clone());
        std::thread::spawn(move || {
            let start = Instant::now();
            while !flag.load(Ordering::Relaxed) {
                if start.elapsed() > LIFETIME {
                    // SAFETY: signals our own child, still unreaped (the flag is set before it is).
                    unsafe { libc::kill(pid, libc::SIGKILL) };
                    return;
                }
                std::thread::sleep(Duration::from_millis(100));
            }
        });
        let mut b = Browser {
            child,
            to: cmd_write,
            from: BufReader::new(reply_read),
            next_id: 0,
            session: String::new(),
            done,
            log: Vec::new(),
            _profile: profile,
        };
        let target = b.call("Target.createTarget", json!({ "url": "about:blank" }))["targetId"].clone();
        b.session = b.call("Target.attachToTarget", json!({ "targetId": target, "flatten": true }))["sessionId"]
            .as_str()
            .unwrap()
            .to_string();
        b.call("Runtime.enable", json!({}));
        b.call("Log.enable", json!({}));
        b.call("Page.enable", json!({}));
        b.call(
            "Emulation.setDeviceMetricsOverride",
            json!({ "width": width, "height": height, "deviceScaleFactor": 1, "mobile": false }),
        );
        b
    }

    /// Sends a command (to the page, once attached) and returns its result,
    /// collecting console and log events that arrive meanwhile.
    pub fn call(&mut self, method: &str, params: Value) -> Value {
        self.next_id += 1;
        let id = self.next_id;
        let mut msg = json!({ "id": id, "method": method, "params": params });
        if !self.session.is_empty() {
            msg["sessionId"] = json!(self.session);
        }
        let mut bytes = serde_json::to_vec(&msg).unwrap();
        bytes.push(0);
        self.to.write_all(&bytes).unwrap_or_else(|e| panic!("the browser is gone ({e}) before {method}"));
        loop {
            let mut buf = Vec::new();
            let n = self.from.read_until(0, &mut buf).unwrap();
            assert!(n > 0, "the browser exited while answering {method} (killed after {LIFETIME:?}?)");
            buf.pop();
            let reply: Value = serde_json::from_slice(&buf).unwrap();
            if reply["id"] == id {
                if let Some(err) = reply.get("error") {
                    panic!("{method} failed: {err}");
                }
                return reply["result"].clone();
            }
            self.note_event(&reply);
        }
    }

    fn note_event(&mut self, event: &Value) {
        let p = &event["params"];
        match event["method"].as_str() {
            Some("Runtime.consoleAPICalled") => {
                let args: Vec<String> =
                    p["args"].as_array().into_iter().flatten().map(|a| a["value"].to_string()).collect();
                self.log.push(format!("console.{}: {}", p["type"].as_str().unwrap_or("?"), args.join(" ")));
            }
            Some("Runtime.exceptionThrown") => self.log.push(format!("exception: {}", p["exceptionDetails"])),
            Some("Log.entryAdded") => self.log.push(format!(
                "{} ({}): {}",
                p["entry"]["level"].as_str().unwrap_or("?"),
                p["entry"]["source"].as_str().unwrap_or("?"),
                p["entry"]["text"].as_str().unwrap_or("?")
            )),
            _ => {}
        }
    }

    /// The value of a JavaScript expression in the page.
    pub fn eval(&mut self, expr: &str) -> Value {
        let r =
            self.call("Runtime.evaluate", json!({ "expression": expr, "returnByValue": true, "awaitPromise": true }));
        if let Some(e) = r.get("exceptionDetails") {
            panic!("evaluating {expr:?} threw: {e}");
        }
        r["result"]["value"].clone()
    }

    /// Opens `path` and waits until `ready` (an expression) is true.
    pub fn open(&mut self, path: &Path, ready: &str) {
        self.call("Page.navigate", json!({ "url": format!("file://{}", path.display()) }));
        let start = Instant::now();
        // While the new document is still coming, `ready` may not evaluate yet.
        let probe = format!("(() => {{ try {{ return Boolean({ready}); }} catch (e) {{ return false; }} }})()");
        while self.eval(&probe) != json!(true) {
            assert!(
                start.elapsed() < LIFETIME / 2,
                "{} never got to `{ready}`; log:\n{}",
                path.display(),
                self.log.join("\n")
            );
            std::thread::sleep(Duration::from_millis(100));
        }
    }

    /// A screenshot of the viewport.
    pub fn screenshot(&mut self) -> image::RgbImage {
        let r = self.call("Page.captureScreenshot", json!({ "format": "png" }));
        let png = base64::engine::general_purpose::STANDARD.decode(r["data"].as_str().unwrap()).unwrap();
        image::load_from_memory(&png).unwrap().to_rgb8()
    }

    /// A left click at viewport pixel `(x, y)`.
    pub fn click(&mut self, x: f64, y: f64) {
        for (kind, button, buttons) in
            [("mouseMoved", "none", 0), ("mousePressed", "left", 1), ("mouseReleased", "left", 0)]
        {
            self.call(
                "Input.dispatchMouseEvent",
                json!({ "type": kind, "x": x, "y": y, "button": button, "buttons": buttons, "clickCount": 1 }),
            );
        }
    }
}

impl Drop for Browser {
    fn drop(&mut self) {
        self.session.clear();
        let mut bytes = serde_json::to_vec(&json!({ "id": 0, "method": "Browser.close" })).unwrap();
        bytes.push(0);
        let _ = self.to.write_all(&bytes);
        let start = Instant::now();
        while start.elapsed() < Duration::from_secs(10) {
            if let Ok(Some(_)) = self.child.try_wait() {
                break;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        self.done.store(true, Ordering::Relaxed);
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}
