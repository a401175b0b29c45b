//! The live view's front door: a TCP listener on the user's address in front of the
//! `foxglove` crate's WebSocket server (which listens on a loopback port of its own), so
//! that every client of the Foxglove WebSocket protocol's first version is served under
//! either of its two names.
//!
//! The protocol's published specification, Lichtblick, PlotJuggler's Foxglove bridge and
//! the `@foxglove/ws-protocol` client library offer the subprotocol
//! `foxglove.websocket.v1`; the `foxglove` crate accepts only `foxglove.sdk.v1` and
//! `foxglove.sdk.v1.1` (the same messages) and cannot be told otherwise. The front reads
//! each client's HTTP upgrade request (at most [`MAX_HEAD`] bytes, within
//! [`HANDSHAKE_TIMEOUT`]), adds `foxglove.sdk.v1` where the client offers the older name,
//! forwards it, gives the server's answer back under the name the client offered, and
//! from then on copies bytes both ways untouched. A client that offers neither name gets
//! the server's own 400. At most [`MAX_CLIENTS`] clients at once; one more is answered
//! 503 and closed.

use std::collections::HashMap;
use std::io::{self, Read, Write};
use std::net::{Shutdown, SocketAddr, TcpListener, TcpStream};
use std::os::fd::AsRawFd;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;

/// The subprotocol name of the published specification and its clients.
pub const LEGACY: &str = "foxglove.websocket.v1";
/// The same protocol under the name the `foxglove` crate accepts.
pub const SDK: &str = "foxglove.sdk.v1";
/// The crate's newer variant (schemas in a table); forwarded as it is.
const SDK_1_1: &str = "foxglove.sdk.v1.1";

/// The largest HTTP head (request or response) the front reads.
pub const MAX_HEAD: usize = 16 * 1024;
/// How long a client or the server may take to send its HTTP head.
pub const HANDSHAKE_TIMEOUT: Duration = Duration::from_secs(5);
/// Clients served at once.
pub const MAX_CLIENTS: usize = 16;

/// The header whose tokens are the offered (request) or chosen (response) subprotocols.
fn is_protocol_header(line: &str) -> Option<&str> {
    let (name, value) = line.split_once(':')?;
    name.trim()
        .eq_ignore_ascii_case("sec-websocket-protocol")
        .then_some(value)
}

/// The request head with `foxglove.sdk.v1` offered wherever the client offers the older
/// name, and whether the server's answer must be renamed back (the client offered the
/// older name and neither of the crate's).
pub fn rewrite_request(head: &str) -> (String, bool) {
    let mut offered: Vec<String> = Vec::new();
    for line in head.split("\r\n") {
        if let Some(value) = is_protocol_header(line) {
            offered.extend(value.split(',').map(|t| t.trim().to_string()));
        }
    }
    let legacy = offered.iter().any(|t| t == LEGACY);
    let sdk = offered.iter().any(|t| t == SDK || t == SDK_1_1);
    if !legacy || sdk {
        return (head.to_string(), false);
    }
    let lines: Vec<String> = head
        .split("\r\n")
        .map(|line| match is_protocol_header(line) {
            Some(value) => {
                let tokens: Vec<&str> = value
                    .split(',')
                    .map(str::trim)
                    .map(|t| if t == LEGACY { SDK } else { t })
                    .collect();
                format!("Sec-WebSocket-Protocol: {}", tokens.join(", "))
            }
            None => line.to_string(),
        })
        .collect();
    (lines.join("\r\n"), true)
}

/// The response head with the chosen subprotocol `foxglove.sdk.v1` named
/// `foxglove.websocket.v1`, as the client offered it.
pub fn rewrite_response(head: &str) -> String {
    head.split("\r\n")
        .map(|line| match is_protocol_header(line) {
            Some(value) if value.trim() == SDK => format!("Sec-WebSocket-Protocol: {LEGACY}"),
            _ => line.to_string(),
        })
        .collect::<Vec<_>>()
        .join("\r\n")
}

/// Reads an HTTP head (up to and including the blank line) from `s`: the head and the
/// bytes read past it. Fails on a head over [`MAX_HEAD`] bytes, one that is not UTF-8,
/// or a stream that ends first.
fn read_head(s: &mut TcpStream) -> io::Result<(String, Vec<u8>)> {
    let mut buf = Vec::with_capacity(1024);
    let mut chunk = [0u8; 2048];
    loop {
        let n = s.read(&mut chunk)?;
        if n == 0 {
            return Err(io::Error::new(
                io::ErrorKind::UnexpectedEof,
                "closed before the HTTP head ended",
            ));
        }
        let from = buf.len().saturating_sub(3);
        buf.extend_from_slice(&chunk[..n]);
        if let Some(k) = buf[from..].windows(4).position(|w| w == b"\r\n\r\n") {
            let end = from + k + 4;
            let rest = buf.split_off(end);
            let head = String::from_utf8(buf)
                .map_err(|_| io::Error::new(io::ErrorKind::InvalidData, "an HTTP head that is not UTF-8"))?;
            return Ok((head, rest));
        }
        if buf.len() > MAX_HEAD {
            return Err(io::Error::new(io::ErrorKind::InvalidData, "an HTTP head over 16 KiB"));
        }
    }
}

/// Copies `from` to `to` until either ends, then closes both.
fn pump(mut from: TcpStream, mut to: TcpStream) {
    let _ = io::copy(&mut from, &mut to);
    let _ = to.shutdown(Shutdown::Both);
    let _ = from.shutdown(Shutdown::Both);
}

/// One client: the handshake, renamed where needed, then bytes both ways.
fn serve(mut client: TcpStream, upstream: SocketAddr) -> io::Result<()> {
    client.set_read_timeout(Some(HANDSHAKE_TIMEOUT))?;
    client.set_write_timeout(Some(HANDSHAKE_TIMEOUT))?;
    let (head, rest) = read_head(&mut client)?;
    let (request, rename) = rewrite_request(&head);
    let mut up = TcpStream::connect_timeout(&upstream, HANDSHAKE_TIMEOUT)?;
    up.set_read_timeout(Some(HANDSHAKE_TIMEOUT))?;
    up.write_all(request.as_bytes())?;
    up.write_all(&rest)?;
    let (head, rest) = read_head(&mut up)?;
    let response = if rename { rewrite_response(&head) } else { head };
    client.write_all(response.as_bytes())?;
    client.write_all(&rest)?;
    for s in [&client, &up] {
        s.set_read_timeout(None)?;
        s.set_write_timeout(None)?;
        s.set_nodelay(true)?;
    }
    let (c, u) = (client.try_clone()?, up.try_clone()?);
    let t = std::thread::Builder::new()
        .name("live-view-in".into())
        .spawn(move || pump(c, u))?;
    pump(up, client);
    let _ = t.join();
    Ok(())
}

/// The listener, its clients, and the thread that accepts them.
pub struct Front {
    addr: SocketAddr,
    stop: Arc<AtomicBool>,
    clients: Arc<Mutex<HashMap<u64, TcpStream>>>,
    accept: Option<JoinHandle<()>>,
}

impl Front {
    /// Listens on `addr` and serves each client through `upstream`.
    pub fn start(addr: SocketAddr, upstream: SocketAddr) -> io::Result<Front> {
        let listener = TcpListener::bind(addr)?;
        let addr = listener.local_addr()?;
        let stop = Arc::new(AtomicBool::new(false));
        let clients: Arc<Mutex<HashMap<u64, TcpStream>>> = Arc::default();
        let accept = {
            let (stop, clients) = (stop.clone(), clients.clone());
            std::thread::Builder::new()
                .name("live-view-accept".into())
                .spawn(move || accept_loop(listener, upstream, &stop, &clients))?
        };
        Ok(Front {
            addr,
            stop,
            clients,
            accept: Some(accept),
        })
    }

    /// The address it listens on (the port chosen where the user gave 0).
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }
}

/// Whether `listener` has a connection waiting, looking for at most 100 ms.
fn readable(listener: &TcpListener) -> bool {
    let mut fd = libc::pollfd {
        fd: listener.as_raw_fd(),
        events: libc::POLLIN,
        revents: 0,
    };
    // SAFETY: one valid pollfd, the listener's open descriptor.
    unsafe { libc::poll(&mut fd, 1, 100) > 0 }
}

fn accept_loop(
    listener: TcpListener,
    upstream: SocketAddr,
    stop: &AtomicBool,
    clients: &Arc<Mutex<HashMap<u64, TcpStream>>>,
) {
    static NEXT: AtomicU64 = AtomicU64::new(0);
    while !stop.load(Ordering::Relaxed) {
        if !readable(&listener) {
            continue;
        }
        let Ok((mut client, _)) = listener.accept() else {
            continue;
        };
        let id = NEXT.fetch_add(1, Ordering::Relaxed);
        {
            let mut held = clients.lock().unwrap_or_else(|p| p.into_inner());
            if held.len() >= MAX_CLIENTS {
                let _ = client.set_write_timeout(Some(Duration::from_millis(100)));
                let _ = client
                    .write_all(b"HTTP/1.1 503 Service Unavailable\r\nContent-Length: 0\r\nConnection: close\r\n\r\n");
                continue;
            }
            match client.try_clone() {
                Ok(c) => held.insert(id, c),
                Err(_) => continue,
            };
        }
        let held = clients.clone();
        let spawned = std::thread::Builder::new()
            .name("live-view-client".into())
            .spawn(move || {
                let _ = serve(client, upstream);
                held.lock().unwrap_or_else(|p| p.into_inner()).remove(&id);
            });
        if spawned.is_err() {
            if let Some(c) = clients.lock().unwrap_or_else(|p| p.into_inner()).remove(&id) {
                let _ = c.shutdown(Shutdown::Both);
            }
        }
    }
}

impl Drop for Front {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.accept.take() {
            let _ = t.join();
        }
        for c in self.clients.lock().unwrap_or_else(|p| p.into_inner()).values() {
            let _ = c.shutdown(Shutdown::Both);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const REQ: &str = "GET / HTTP/1.1\r\nHost: h\r\nUpgrade: websocket\r\nSec-WebSocket-Key: k\r\n";

    #[test]
    fn the_older_name_is_offered_as_the_crates_and_answered_back_under_it() {
        let (req, rename) = rewrite_request(&format!("{REQ}sec-websocket-protocol: {LEGACY}\r\n\r\n"));
        assert!(rename);
        assert!(req.contains(&format!("Sec-WebSocket-Protocol: {SDK}\r\n")), "{req}");
        assert!(!req.contains(LEGACY), "{req}");
        assert!(req.starts_with(REQ) && req.ends_with("\r\n\r\n"), "{req}");
        let resp = rewrite_response(&format!(
            "HTTP/1.1 101 Switching Protocols\r\nsec-websocket-protocol: {SDK}\r\nsec-websocket-accept: a\r\n\r\n"
        ));
        assert!(
            resp.contains(&format!("Sec-WebSocket-Protocol: {LEGACY}\r\n")),
            "{resp}"
        );
        assert!(resp.contains("sec-websocket-accept: a\r\n\r\n"), "{resp}");
    }

    #[test]
    fn other_offers_pass_untouched() {
        for offer in [
            SDK,
            SDK_1_1,
            "x.v1",
            &format!("{LEGACY}, {SDK}"),
            &format!("{SDK_1_1},{LEGACY}"),
        ] {
            let head = format!("{REQ}Sec-WebSocket-Protocol: {offer}\r\n\r\n");
            assert_eq!(rewrite_request(&head), (head.clone(), false), "{offer}");
        }
        let head = format!("{REQ}\r\n");
        assert_eq!(rewrite_request(&head), (head.clone(), false));
    }

    #[test]
    fn several_tokens_and_header_lines_keep_their_order() {
        let (req, rename) = rewrite_request(&format!(
            "{REQ}Sec-WebSocket-Protocol: a.b, {LEGACY}\r\nSEC-WEBSOCKET-PROTOCOL: c\r\n\r\n"
        ));
        assert!(rename);
        assert!(
            req.contains(&format!(
                "Sec-WebSocket-Protocol: a.b, {SDK}\r\nSec-WebSocket-Protocol: c\r\n"
            )),
            "{req}"
        );
        // only the exact answer foxglove.sdk.v1 is renamed
        let resp = format!("HTTP/1.1 101 x\r\nSec-WebSocket-Protocol: {SDK_1_1}\r\n\r\n");
        assert_eq!(rewrite_response(&resp), resp);
    }

    /// A server that answers each connection's head with `answer` and then echoes.
    fn fake_server(answer: &'static str) -> SocketAddr {
        let l = TcpListener::bind("127.0.0.1:0").unwrap();
        let addr = l.local_addr().unwrap();
        std::thread::spawn(move || {
            for s in l.incoming() {
                let mut s = s.unwrap();
                std::thread::spawn(move || {
                    let (head, _) = read_head(&mut s).unwrap();
                    s.write_all(answer.as_bytes()).unwrap();
                    s.write_all(head.as_bytes()).unwrap();
                    let mut b = [0u8; 64];
                    while let Ok(n) = s.read(&mut b) {
                        if n == 0 || s.write_all(&b[..n]).is_err() {
                            break;
                        }
                    }
                });
            }
        });
        addr
    }

    #[test]
    fn a_connection_through_the_front_is_renamed_then_copied_both_ways() {
        let up = fake_server("HTTP/1.1 101 Switching Protocols\r\nSec-WebSocket-Protocol: foxglove.sdk.v1\r\n\r\n");
        let front = Front::start("127.0.0.1:0".parse().unwrap(), up).unwrap();
        let mut c = TcpStream::connect(front.addr()).unwrap();
        c.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
        c.write_all(format!("{REQ}Sec-WebSocket-Protocol: {LEGACY}\r\n\r\n").as_bytes())
            .unwrap();
        let (answer, rest) = read_head(&mut c).unwrap();
        assert!(
            answer.contains(&format!("Sec-WebSocket-Protocol: {LEGACY}\r\n")),
            "{answer}"
        );
        // the server saw the crate's name (it echoes the request head after its answer)
        let mut seen = String::from_utf8(rest).unwrap();
        while !seen.ends_with("\r\n\r\n") {
            let mut b = [0u8; 256];
            let n = c.read(&mut b).unwrap();
            assert!(n > 0);
            seen.push_str(std::str::from_utf8(&b[..n]).unwrap());
        }
        assert!(seen.contains(&format!("Sec-WebSocket-Protocol: {SDK}\r\n")), "{seen}");
        c.write_all(b"\x81\x02hi").unwrap();
        let mut b = [0u8; 4];
        c.read_exact(&mut b).unwrap();
        assert_eq!(&b, b"\x81\x02hi");
        // the front's end closes its clients
        drop(front);
        assert_eq!(c.read(&mut b).unwrap_or(0), 0);
    }

    #[test]
    fn a_head_that_never_ends_is_dropped() {
        let l = TcpListener::bind("127.0.0.1:0").unwrap();
        let mut c = TcpStream::connect(l.local_addr().unwrap()).unwrap();
        let (mut s, _) = l.accept().unwrap();
        c.write_all(&vec![b'a'; MAX_HEAD + 4096]).unwrap();
        let e = read_head(&mut s).unwrap_err();
        assert_eq!(e.kind(), io::ErrorKind::InvalidData, "{e}");
        drop(c);
        let e = read_head(&mut s).unwrap_err();
        assert!(
            matches!(e.kind(), io::ErrorKind::UnexpectedEof | io::ErrorKind::ConnectionReset),
            "{e}"
        );
    }
}
