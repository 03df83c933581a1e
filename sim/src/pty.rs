//! Pseudo-terminal pairs, raw: the simulated devices (the NXT brick, the
//! serial boards of the tests) sit on the master side, the drivers open the
//! slave's path as a real serial port.

use std::fs::File;
use std::os::fd::FromRawFd;

/// A pseudo-terminal pair.
#[derive(Debug)]
pub struct Pty {
    /// The device's side.
    pub master: File,
    /// The slave's path (`/dev/pts/N`), for a driver to open.
    pub path: String,
    /// The slave, held open until the driver has opened its path (a pty
    /// whose slave closes hangs up).
    pub slave: File,
}

/// Opens a pair; `size` = (rows, columns) of the terminal, for programs
/// that draw on it.
pub fn open(size: Option<(u16, u16)>) -> std::io::Result<Pty> {
    let (mut master, mut slave) = (0, 0);
    let winsize = size.map(|(rows, cols)| libc::winsize { ws_row: rows, ws_col: cols, ws_xpixel: 0, ws_ypixel: 0 });
    let winp = winsize.as_ref().map_or(std::ptr::null(), |w| w as *const libc::winsize);
    // SAFETY: openpty writes two descriptors we then own; the size outlives the call
    if unsafe { libc::openpty(&mut master, &mut slave, std::ptr::null_mut(), std::ptr::null(), winp) } != 0 {
        return Err(std::io::Error::last_os_error());
    }
    // SAFETY: both descriptors were just opened for us
    let (master_file, slave_file) = unsafe { (File::from_raw_fd(master), File::from_raw_fd(slave)) };
    // ttyname_r: ptys are opened from several threads at once
    let mut buf = [0 as libc::c_char; 128];
    // SAFETY: the buffer outlives the call and its length is given
    if unsafe { libc::ttyname_r(slave, buf.as_mut_ptr(), buf.len()) } != 0 {
        return Err(std::io::Error::last_os_error());
    }
    // SAFETY: ttyname_r wrote a NUL-terminated name into buf
    let path = unsafe { std::ffi::CStr::from_ptr(buf.as_ptr()) }.to_string_lossy().to_string();
    Ok(Pty { master: master_file, path, slave: slave_file })
}

#[cfg(test)]
mod tests {
    use std::io::{Read, Write};

    #[test]
    fn bytes_written_on_the_slave_s_path_reach_the_master() {
        let mut p = super::open(Some((40, 160))).unwrap();
        assert!(p.path.starts_with("/dev/pts/"), "{}", p.path);
        let mut s = std::fs::OpenOptions::new().write(true).open(&p.path).unwrap();
        s.write_all(b"ping\n").unwrap();
        let mut buf = [0u8; 4];
        p.master.read_exact(&mut buf).unwrap();
        assert_eq!(&buf, b"ping");
    }
}
