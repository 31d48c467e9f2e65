//! The IO around the controller: the tick task, the RTDE listener (30004), the primary and
//! secondary interfaces (30001 / 30002) and the dashboard server (29999).

use std::collections::HashMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;

use tokio::io::{AsyncBufReadExt, AsyncReadExt, AsyncWriteExt, BufReader};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::mpsc;
use tokio::task::AbortHandle;

use skind::rtde::secondary;
use skind::rtde::wire::PackageBuffer;

use super::controller::{ConnStream, Controller, Outbound};
use super::dashboard;
use super::session::ServerSession;

/// State shared by every task.
pub struct Shared {
    pub ctl: Mutex<Controller>,
    pub next_id: AtomicU64,
    /// Connection tasks by id (RTDE, secondary, dashboard), for "disconnect all".
    pub tasks: Mutex<HashMap<u64, AbortHandle>>,
}

impl Shared {
    pub fn new(ctl: Controller) -> Self {
        Self { ctl: Mutex::new(ctl), next_id: AtomicU64::new(1), tasks: Mutex::new(HashMap::new()) }
    }

    /// The controller, even if a task panicked while holding it.
    pub fn lock(&self) -> MutexGuard<'_, Controller> {
        self.ctl.lock().unwrap_or_else(|e| e.into_inner())
    }

    fn tasks(&self) -> MutexGuard<'_, HashMap<u64, AbortHandle>> {
        self.tasks.lock().unwrap_or_else(|e| e.into_inner())
    }

    pub fn disconnect_all(&self) {
        let handles: Vec<AbortHandle> = self.tasks().drain().map(|(_, h)| h).collect();
        for h in handles {
            h.abort();
        }
        let mut c = self.lock();
        let ids: Vec<u64> = c.conns.keys().copied().collect();
        for id in ids {
            c.drop_connection(id);
        }
    }
}

/// Steps the controller once per cycle, on a thread of its own that sleeps to absolute
/// CLOCK_MONOTONIC deadlines: a real controller's packages come on a precise clock, and a tokio
/// interval would jitter them by up to its 1 ms timer resolution (which made skind's phase lock
/// miss a quarter of its cycles). Late cycles are caught up (burst), so the timestamp advances
/// exactly one step per cycle and no cycle's package is skipped. Ends when `stop` is set.
pub fn spawn_cycle_thread(
    shared: Arc<Shared>,
    period: Duration,
    stop: Arc<std::sync::atomic::AtomicBool>,
) -> std::io::Result<std::thread::JoinHandle<()>> {
    use skind::runtime::rt::{monotonic_ns, sleep_until_ns};
    let period_ns = period.as_nanos().max(1) as u64;
    std::thread::Builder::new().name("ur-sim-cycle".into()).spawn(move || {
        let mut next = monotonic_ns() + period_ns;
        while !stop.load(Ordering::Relaxed) {
            sleep_until_ns(next);
            shared.lock().tick();
            next += period_ns;
        }
    })
}

/// Removes a connection's state when its task ends or is aborted.
struct ConnGuard {
    shared: Arc<Shared>,
    id: u64,
}

impl Drop for ConnGuard {
    fn drop(&mut self) {
        self.shared.lock().drop_connection(self.id);
        self.shared.tasks().remove(&self.id);
    }
}

fn spawn_conn<F>(shared: &Arc<Shared>, id: u64, fut: F)
where
    F: std::future::Future<Output = ()> + Send + 'static,
{
    let h = tokio::spawn(fut);
    shared.tasks().insert(id, h.abort_handle());
}

pub async fn rtde_listener(shared: Arc<Shared>, l: TcpListener) {
    loop {
        let Ok((s, peer)) = l.accept().await else { continue };
        let _ = s.set_nodelay(true);
        let id = shared.next_id.fetch_add(1, Ordering::Relaxed);
        tracing::info!(connection = id, %peer, "ur-sim: RTDE client connected");
        let sh = shared.clone();
        spawn_conn(&shared, id, async move {
            let _guard = ConnGuard { shared: sh.clone(), id };
            rtde_connection(sh, s, id).await;
            tracing::info!(connection = id, "ur-sim: RTDE client gone");
        });
    }
}

async fn rtde_connection(shared: Arc<Shared>, s: TcpStream, id: u64) {
    let (mut rd, mut wr) = s.into_split();
    let (tx, mut rx) = mpsc::channel::<Outbound>(4096);
    shared.lock().conns.insert(
        id,
        ConnStream {
            version: Default::default(),
            started: false,
            output: None,
            output_invalid: false,
            tx: tx.clone(),
            sent: 0,
            overflows: 0,
        },
    );
    let sh = shared.clone();
    let writer = async move {
        while let Some(o) = rx.recv().await {
            let lat = sh.lock().latency;
            if !lat.is_zero() {
                tokio::time::sleep_until((o.created + lat).into()).await;
            }
            if wr.write_all(&o.bytes).await.is_err() {
                break;
            }
        }
    };
    let reader = async move {
        let mut sess = ServerSession::new(id);
        let mut fb = PackageBuffer::with_capacity(8192);
        let mut out = Vec::with_capacity(1024);
        loop {
            let n = match rd.read(fb.spare(4096)).await {
                Ok(0) | Err(_) => break,
                Ok(n) => n,
            };
            fb.commit(n);
            out.clear();
            {
                let mut c = shared.lock();
                loop {
                    match fb.next_package() {
                        Ok(Some(f)) => sess.handle(&mut c, f, &mut out),
                        Ok(None) => break,
                        Err(e) => {
                            tracing::warn!(connection = id, "ur-sim: framing error, closing: {e}");
                            return;
                        }
                    }
                }
            }
            if !out.is_empty()
                && tx.send(Outbound { bytes: out.clone(), created: std::time::Instant::now() }).await.is_err()
            {
                break;
            }
        }
    };
    tokio::select! {
        _ = writer => {},
        _ = reader => {},
    }
}

/// Which of the controller's script interfaces a listener is. Both take URScript; as on a real
/// controller, only the primary sends robot messages (a script that does not compile is answered
/// with a RUNTIME_EXCEPTION there), the secondary only version and state messages.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ScriptInterface {
    Primary,
    Secondary,
}

/// A script interface: greets every client with a VERSION message, as a controller does, reads a
/// script (until the connection closes, or a complete top-level `def ... end` block), hands it to
/// the controller and, on the primary interface, answers a script that does not compile with a
/// RUNTIME_EXCEPTION message.
pub async fn script_listener(shared: Arc<Shared>, l: TcpListener, interface: ScriptInterface) {
    loop {
        let Ok((s, peer)) = l.accept().await else { continue };
        let id = shared.next_id.fetch_add(1, Ordering::Relaxed);
        tracing::info!(%peer, ?interface, "ur-sim: script interface client connected");
        let sh = shared.clone();
        spawn_conn(&shared, id, async move {
            let _guard = ConnGuard { shared: sh.clone(), id };
            let (rd, mut wr) = s.into_split();
            let v = sh.lock().version;
            let now_us = || (sh.lock().timestamp() * 1e6) as u64;
            let greeting =
                secondary::encode_version(now_us(), v.major as u8, v.minor as u8, v.bugfix as i32, v.build as i32);
            if wr.write_all(&greeting).await.is_err() {
                return;
            }
            let mut lines = BufReader::new(rd).lines();
            let mut script = String::new();
            let mut in_def = false;
            loop {
                let line = match tokio::time::timeout(Duration::from_secs(60), lines.next_line()).await {
                    Ok(Ok(Some(l))) => l,
                    _ => break,
                };
                if script.len() > 1 << 20 {
                    tracing::warn!("ur-sim: script over 1 MiB, dropped");
                    return;
                }
                script.push_str(&line);
                script.push('\n');
                if line.starts_with("def ") || line.starts_with("sec ") {
                    in_def = true;
                } else if in_def && line.trim_end() == "end" {
                    let taken = sh.lock().load_script(&script);
                    if let (Err(e), ScriptInterface::Primary) = (taken, interface) {
                        let message = secondary::encode_runtime_exception(now_us(), e.line, e.column, &e.text);
                        if wr.write_all(&message).await.is_err() {
                            return;
                        }
                    }
                    script.clear();
                    in_def = false;
                }
            }
            if !script.trim().is_empty() && !in_def {
                let _ = sh.lock().load_script(&script);
            }
        });
    }
}

pub async fn dashboard_listener(shared: Arc<Shared>, l: TcpListener) {
    loop {
        let Ok((s, _)) = l.accept().await else { continue };
        let id = shared.next_id.fetch_add(1, Ordering::Relaxed);
        let sh = shared.clone();
        spawn_conn(&shared, id, async move {
            let _guard = ConnGuard { shared: sh.clone(), id };
            let (rd, mut wr) = s.into_split();
            if wr.write_all(b"Connected: Universal Robots Dashboard Server\n").await.is_err() {
                return;
            }
            let mut lines = BufReader::new(rd).lines();
            while let Ok(Some(line)) = lines.next_line().await {
                let (answer, close) = {
                    let mut c = sh.lock();
                    dashboard::answer(&mut c, &line)
                };
                if wr.write_all(format!("{answer}\n").as_bytes()).await.is_err() || close {
                    break;
                }
            }
        });
    }
}
