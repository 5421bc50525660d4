//! Serves a [`VirtualBus`](super::VirtualBus) on a Linux pseudo-terminal.
//!
//! The master side stays here; the slave side (`/dev/pts/N`) is what clients open as a serial
//! port. The slave is put in raw mode (otherwise the line discipline would mangle 0x0A and
//! 0x0D bytes and echo requests back) and one descriptor of it is kept open, so that the pty
//! survives clients coming and going. Emulated time follows the wall clock.

use super::{SharedBus, lock};
use crate::error::{HwError, Result};
use std::ffi::CStr;
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::Instant;

fn last_os(what: &str) -> HwError {
    HwError::os(what, std::io::Error::last_os_error())
}

/// Opens a pty pair: (master, slave, slave path), the slave in raw mode.
fn open_pty() -> Result<(OwnedFd, OwnedFd, PathBuf)> {
    // SAFETY: plain libc calls on descriptors this function owns; ptsname_r writes into `name`
    // at most its length.
    unsafe {
        let m = libc::posix_openpt(libc::O_RDWR | libc::O_NOCTTY | libc::O_CLOEXEC);
        if m < 0 {
            return Err(last_os("posix_openpt"));
        }
        let master = OwnedFd::from_raw_fd(m);
        if libc::grantpt(m) != 0 || libc::unlockpt(m) != 0 {
            return Err(last_os("grantpt/unlockpt"));
        }
        let mut name = [0 as libc::c_char; 128];
        if libc::ptsname_r(m, name.as_mut_ptr(), name.len()) != 0 {
            return Err(last_os("ptsname_r"));
        }
        let path = PathBuf::from(CStr::from_ptr(name.as_ptr()).to_string_lossy().into_owned());
        let s = libc::open(
            name.as_ptr(),
            libc::O_RDWR | libc::O_NOCTTY | libc::O_CLOEXEC,
        );
        if s < 0 {
            return Err(last_os("open pty slave"));
        }
        let slave = OwnedFd::from_raw_fd(s);
        let mut t: libc::termios = std::mem::zeroed();
        if libc::tcgetattr(s, &mut t) != 0 {
            return Err(last_os("tcgetattr on pty slave"));
        }
        libc::cfmakeraw(&mut t);
        libc::cfsetispeed(&mut t, libc::B1000000);
        libc::cfsetospeed(&mut t, libc::B1000000);
        if libc::tcsetattr(s, libc::TCSANOW, &t) != 0 {
            return Err(last_os("tcsetattr on pty slave"));
        }
        Ok((master, slave, path))
    }
}

/// Replaces `link` by a symbolic link to `target`; refuses to remove anything but a link.
fn make_link(link: &Path, target: &Path) -> Result<()> {
    match std::fs::symlink_metadata(link) {
        Ok(m) if m.file_type().is_symlink() => std::fs::remove_file(link)
            .map_err(|e| HwError::os(format!("remove old link {}", link.display()), e))?,
        Ok(_) => {
            return Err(HwError::invalid(format!(
                "{} exists and is not a symbolic link; refusing to replace it",
                link.display()
            )));
        }
        Err(_) => {}
    }
    std::os::unix::fs::symlink(target, link).map_err(|e| {
        HwError::os(
            format!("link {} -> {}", link.display(), target.display()),
            e,
        )
    })
}

/// A virtual bus served on a pty by a background thread; stops (and removes its link) on drop.
pub struct PtyServer {
    bus: SharedBus,
    slave_path: PathBuf,
    link: Option<PathBuf>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl PtyServer {
    /// Serves `bus` on a new pty; `link`, when given, becomes a symbolic link to its slave.
    pub fn start(bus: SharedBus, link: Option<&Path>) -> Result<Self> {
        let (master, slave, slave_path) = open_pty()?;
        if let Some(l) = link {
            make_link(l, &slave_path)?;
        }
        let stop = Arc::new(AtomicBool::new(false));
        let (b, s) = (bus.clone(), stop.clone());
        let thread = std::thread::Builder::new()
            .name("virtual-bus".into())
            .spawn(move || serve(master, slave, b, s))
            .map_err(|e| HwError::os("spawn the virtual bus thread", e))?;
        Ok(Self {
            bus,
            slave_path,
            link: link.map(Path::to_path_buf),
            stop,
            thread: Some(thread),
        })
    }

    /// The path clients should open: the link if one was made, else the slave.
    pub fn path(&self) -> &Path {
        self.link.as_deref().unwrap_or(&self.slave_path)
    }

    /// The pty slave (`/dev/pts/N`).
    pub fn slave_path(&self) -> &Path {
        &self.slave_path
    }

    /// The bus being served.
    pub fn bus(&self) -> &SharedBus {
        &self.bus
    }

    /// True while the serving thread runs (false after a `vanished` fault).
    pub fn is_running(&self) -> bool {
        self.thread.as_ref().is_some_and(|t| !t.is_finished())
    }
}

impl Drop for PtyServer {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
        if let Some(l) = &self.link
            && std::fs::read_link(l).is_ok_and(|t| t == self.slave_path)
        {
            let _ = std::fs::remove_file(l);
        }
    }
}

/// Writes all of `bytes` to the master, waiting up to 100 ms for room; drops the rest after.
fn write_master(fd: i32, mut bytes: &[u8]) {
    let deadline = Instant::now() + std::time::Duration::from_millis(100);
    while !bytes.is_empty() && Instant::now() < deadline {
        // SAFETY: fd is the open master; the buffer is valid for its length.
        let n = unsafe { libc::write(fd, bytes.as_ptr().cast(), bytes.len()) };
        if n > 0 {
            bytes = &bytes[n as usize..];
        } else {
            let mut p = libc::pollfd {
                fd,
                events: libc::POLLOUT,
                revents: 0,
            };
            // SAFETY: one valid pollfd.
            unsafe { libc::poll(&mut p, 1, 5) };
        }
    }
}

fn serve(master: OwnedFd, slave: OwnedFd, bus: SharedBus, stop: Arc<AtomicBool>) {
    let fd = master.as_raw_fd();
    let mut buf = [0u8; 4096];
    let mut last = Instant::now();
    while !stop.load(Ordering::SeqCst) {
        let mut p = libc::pollfd {
            fd,
            events: libc::POLLIN,
            revents: 0,
        };
        // SAFETY: one valid pollfd; 1 ms keeps motion smooth while idle.
        let r = unsafe { libc::poll(&mut p, 1, 1) };
        let now = Instant::now();
        let mut b = lock(&bus);
        b.advance((now - last).as_secs_f64());
        last = now;
        if b.faults.vanished {
            break;
        }
        if r > 0 && p.revents & libc::POLLIN != 0 {
            // SAFETY: fd is the open master; buf is valid for its length.
            let n = unsafe { libc::read(fd, buf.as_mut_ptr().cast(), buf.len()) };
            if n > 0 {
                let reply = b.feed(&buf[..n as usize]);
                drop(b);
                if !reply.is_empty() {
                    write_master(fd, &reply);
                }
            }
        }
    }
    // Closing the master hangs up every client of the slave (what unplugging looks like).
    drop(master);
    drop(slave);
}
