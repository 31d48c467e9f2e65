//! skind as a child process (target/release/skind), for the faults that end or freeze the
//! daemon's process: the example arm's config pointed at this process's ur-sim and skin box,
//! every tick recorded (`--record`), signals sent with kill(2).

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};

use skind::runtime::rt::monotonic_ns;

pub struct Ports {
    pub rtde: u16,
    pub script: u16,
    pub dashboard: u16,
    /// The daemon's skin port and the box's command port.
    pub listen: u16,
    pub command: u16,
}

/// Writes `dir/arm.toml`: config/tomm-right-arm.toml on `ports`, its control socket in `dir`.
pub fn write_config(dir: &Path, ports: &Ports) -> PathBuf {
    let root = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/.."));
    let text = std::fs::read_to_string(root.join("config/tomm-right-arm.toml")).expect("the example config");
    let mut doc: toml_edit::DocumentMut = text.parse().expect("the example config is TOML");
    let cells = root.join("config/tomm-right-arm.cells.toml");
    doc["skin"]["cells_file"] = toml_edit::value(cells.display().to_string());
    let boxes = doc["skin"]["box"].as_array_of_tables_mut().expect("[[skin.box]]");
    let b = boxes.get_mut(0).expect("box 1");
    b["listen"] = toml_edit::value(format!("127.0.0.1:{}", ports.listen));
    b["command"] = toml_edit::value(format!("127.0.0.1:{}", ports.command));
    doc["rtde"]["port"] = toml_edit::value(i64::from(ports.rtde));
    doc["rtde"]["script_port"] = toml_edit::value(i64::from(ports.script));
    doc["rtde"]["dashboard_port"] = toml_edit::value(i64::from(ports.dashboard));
    doc["runtime"]["control_socket"] = toml_edit::value(dir.join("skind.sock").display().to_string());
    let path = dir.join("arm.toml");
    std::fs::write(&path, doc.to_string()).expect("the child's config");
    path
}

/// The release skind beside this example (target/release/examples/.. = target/release), or
/// `SKIND_BIN`.
pub fn skind_bin() -> PathBuf {
    if let Some(p) = std::env::var_os("SKIND_BIN") {
        return PathBuf::from(p);
    }
    let exe = std::env::current_exe().expect("this example's path");
    exe.parent().and_then(Path::parent).map(|d| d.join("skind")).expect("target/release/skind")
}

pub struct Skind {
    child: Child,
}

impl Skind {
    /// Starts skind in data mode on `config`, recording every tick to `record`, its log to
    /// `record` with `.log`.
    pub fn start(config: &Path, record: PathBuf) -> Skind {
        let log = std::fs::File::create(record.with_extension("log")).expect("the child's log");
        let child = Command::new(skind_bin())
            .arg("--config")
            .arg(config)
            .args(["--mode", "data", "--record"])
            .arg(&record)
            .stdin(Stdio::null())
            .stdout(log.try_clone().expect("log"))
            .stderr(log)
            .spawn()
            .expect("target/release/skind (cargo build --release --bin skind)");
        Skind { child }
    }

    /// Sends `signal`; returns the CLOCK_MONOTONIC instant just before.
    pub fn signal(&self, signal: i32) -> u64 {
        let t = monotonic_ns();
        // SAFETY: kill(2) on our own child's pid; no memory is touched.
        unsafe { libc::kill(self.child.id() as i32, signal) };
        t
    }

    /// A controlled stop (SIGINT), SIGKILL if it has not ended within 3 s.
    pub fn stop(mut self) {
        if matches!(self.child.try_wait(), Ok(None)) {
            self.signal(libc::SIGINT);
            let t = std::time::Instant::now();
            while matches!(self.child.try_wait(), Ok(None)) && t.elapsed() < std::time::Duration::from_secs(3) {
                std::thread::sleep(std::time::Duration::from_millis(20));
            }
            let _ = self.child.kill();
        }
        let _ = self.child.wait();
    }

    pub fn wait(mut self) {
        let _ = self.child.wait();
    }
}
