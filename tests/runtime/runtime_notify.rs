//! sd_notify against a real bound notify socket: messages arrive whole and in order.

use std::os::unix::net::UnixDatagram;
use std::time::Duration;

use skind::runtime::notify::Notifier;

fn receive_all(sock: &UnixDatagram, n: usize) -> Vec<String> {
    sock.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    let mut buf = [0u8; 4096];
    (0..n)
        .map(|_| {
            let len = sock.recv(&mut buf).expect("notify message");
            String::from_utf8(buf[..len].to_vec()).unwrap()
        })
        .collect()
}

fn sequence(n: &Notifier) {
    n.status("connecting\nto robot").unwrap();
    n.ready().unwrap();
    n.status("active").unwrap();
    n.watchdog().unwrap();
    n.watchdog().unwrap();
    n.stopping().unwrap();
}

const EXPECTED: [&str; 6] =
    ["STATUS=connecting to robot", "READY=1", "STATUS=active", "WATCHDOG=1", "WATCHDOG=1", "STOPPING=1"];

#[test]
fn path_socket_receives_in_order() {
    let dir = std::env::temp_dir().join(format!("skind-notify-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("notify.sock");
    let _ = std::fs::remove_file(&path);
    let server = UnixDatagram::bind(&path).unwrap();
    let n = Notifier::new(path.to_str().unwrap()).unwrap();
    sequence(&n);
    assert_eq!(receive_all(&server, 6), EXPECTED);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn abstract_socket_receives_in_order() {
    use std::os::linux::net::SocketAddrExt;
    let name = format!("skind-notify-test-{}", std::process::id());
    let addr = std::os::unix::net::SocketAddr::from_abstract_name(name.as_bytes()).unwrap();
    let server = UnixDatagram::bind_addr(&addr).unwrap();
    let n = Notifier::new(&format!("@{name}")).unwrap();
    sequence(&n);
    assert_eq!(receive_all(&server, 6), EXPECTED);
}

#[test]
fn missing_socket_is_an_error_not_a_panic() {
    let n = Notifier::new("/nonexistent/skind/notify.sock").unwrap();
    assert!(n.ready().is_err());
}
