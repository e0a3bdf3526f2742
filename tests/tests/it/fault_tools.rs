//! The fault tests' injectors: a small tmpfs (a disk that fills up), a dashboard connection
//! to the simulator (its fault commands), and a TCP forwarder that can be cut (a pulled cable).

use std::io::{BufRead, BufReader, Read, Write};
use std::net::{Shutdown, TcpListener, TcpStream};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// A small tmpfs mounted on a folder for the life of the guard (needs root, as CI has).
pub(crate) struct Tmpfs(PathBuf);

impl Tmpfs {
    pub(crate) fn mount(dir: &Path, bytes: usize) -> Self {
        std::fs::create_dir_all(dir).unwrap();
        let status = std::process::Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={bytes}"), "tmpfs"])
            .arg(dir)
            .status()
            .expect("run mount");
        assert!(
            status.success(),
            "mount a tmpfs on {}: {status}",
            dir.display()
        );
        Self(dir.to_path_buf())
    }
}

/// Whether this process may mount a tmpfs (root with the capability; a container may refuse
/// even root): tried once on a scratch folder.
pub(crate) fn tmpfs_mountable() -> Result<(), String> {
    // SAFETY: geteuid(2) has no preconditions.
    if unsafe { libc::geteuid() } != 0 {
        return Err("mounting a tmpfs needs root".into());
    }
    let dir = tempfile::tempdir().map_err(|e| e.to_string())?;
    let out = std::process::Command::new("mount")
        .args(["-t", "tmpfs", "-o", "size=4096", "tmpfs"])
        .arg(dir.path())
        .output()
        .map_err(|e| format!("mount: {e}"))?;
    if !out.status.success() {
        return Err(format!(
            "mount refused: {}",
            String::from_utf8_lossy(&out.stderr).trim()
        ));
    }
    let _ = std::process::Command::new("umount")
        .arg(dir.path())
        .status();
    Ok(())
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = std::process::Command::new("umount").arg(&self.0).status();
    }
}

/// A dashboard connection to the simulator.
pub(crate) struct Dashboard {
    reader: BufReader<TcpStream>,
    writer: TcpStream,
}

impl Dashboard {
    /// Connects once the simulator listens (it binds the dashboard last of its ports).
    pub(crate) fn connect(addr: std::net::SocketAddr) -> Self {
        let end = Instant::now() + Duration::from_secs(10);
        let stream = loop {
            match TcpStream::connect(addr) {
                Ok(s) => break s,
                Err(_) if Instant::now() < end => std::thread::sleep(Duration::from_millis(20)),
                Err(e) => panic!("simulator dashboard {addr}: {e}"),
            }
        };
        let writer = stream.try_clone().unwrap();
        let mut reader = BufReader::new(stream);
        let mut greeting = String::new();
        reader.read_line(&mut greeting).unwrap();
        Self { reader, writer }
    }

    pub(crate) fn command(&mut self, cmd: &str) {
        writeln!(self.writer, "{cmd}").unwrap();
        let mut reply = String::new();
        self.reader.read_line(&mut reply).unwrap();
        assert!(!reply.starts_with("could not understand"), "{cmd}: {reply}");
    }
}

/// A TCP forwarder between rt-loop and the controller's RTDE port that a test can cut, as a
/// pulled cable or a dead switch would.
pub(crate) struct Proxy {
    port: u16,
    streams: Arc<std::sync::Mutex<Vec<TcpStream>>>,
}

impl Proxy {
    /// Listens on a free loopback port; forwards the first connection (rt-loop's) to `to`.
    pub(crate) fn start(to: std::net::SocketAddr) -> Self {
        let listener = TcpListener::bind("127.0.0.1:0").unwrap();
        let port = listener.local_addr().unwrap().port();
        let streams = Arc::new(std::sync::Mutex::new(Vec::new()));
        let s = streams.clone();
        std::thread::Builder::new()
            .name("rtde-proxy".into())
            .spawn(move || {
                let Ok((client, _)) = listener.accept() else {
                    return;
                };
                let Ok(server) = TcpStream::connect(to) else {
                    return;
                };
                s.lock().unwrap().extend(
                    [client.try_clone(), server.try_clone()]
                        .into_iter()
                        .flatten(),
                );
                forward(client.try_clone().unwrap(), server.try_clone().unwrap());
                forward(server, client);
            })
            .unwrap();
        Self { port, streams }
    }

    pub(crate) fn port(&self) -> u16 {
        self.port
    }

    /// Cuts the connection both ways, at once.
    pub(crate) fn cut(&self) {
        for s in self.streams.lock().unwrap().iter() {
            let _ = s.shutdown(Shutdown::Both);
        }
    }
}

/// Copies `from` to `to` on a thread until either side closes.
fn forward(mut from: TcpStream, mut to: TcpStream) {
    std::thread::Builder::new()
        .name("rtde-forward".into())
        .spawn(move || {
            let mut buf = [0u8; 4096];
            while let Ok(n) = from.read(&mut buf) {
                if n == 0 || to.write_all(&buf[..n]).is_err() {
                    break;
                }
            }
            let _ = to.shutdown(Shutdown::Both);
        })
        .unwrap();
}
