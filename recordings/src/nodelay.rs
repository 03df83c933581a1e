//! TCP_NODELAY for sockets this process did not create itself (the foxglove
//! crate's WebSocket server has no option for it): every TCP socket of the
//! process whose local port is the server's, found through `/proc/self/fd`.
//! Setting the option touches nothing else of the socket.

use std::mem::{size_of, zeroed};

/// The local port of `fd` when it is a TCP (stream, IPv4 or IPv6) socket.
fn tcp_local_port(fd: libc::c_int) -> Option<u16> {
    // SAFETY: getsockopt and getsockname write at most `len` bytes into
    // buffers of that size; an fd that is not a socket fails with ENOTSOCK.
    unsafe {
        let mut kind: libc::c_int = 0;
        let mut len = size_of::<libc::c_int>() as libc::socklen_t;
        if libc::getsockopt(fd, libc::SOL_SOCKET, libc::SO_TYPE, (&mut kind as *mut libc::c_int).cast(), &mut len) != 0 || kind != libc::SOCK_STREAM {
            return None;
        }
        let mut addr: libc::sockaddr_storage = zeroed();
        let mut len = size_of::<libc::sockaddr_storage>() as libc::socklen_t;
        if libc::getsockname(fd, (&mut addr as *mut libc::sockaddr_storage).cast(), &mut len) != 0 {
            return None;
        }
        match addr.ss_family as libc::c_int {
            libc::AF_INET => Some(u16::from_be((*(&addr as *const libc::sockaddr_storage).cast::<libc::sockaddr_in>()).sin_port)),
            libc::AF_INET6 => Some(u16::from_be((*(&addr as *const libc::sockaddr_storage).cast::<libc::sockaddr_in6>()).sin6_port)),
            _ => None,
        }
    }
}

/// Whether `fd` has TCP_NODELAY set.
pub fn is_set(fd: libc::c_int) -> bool {
    let mut on: libc::c_int = 0;
    let mut len = size_of::<libc::c_int>() as libc::socklen_t;
    // SAFETY: writes one c_int.
    unsafe { libc::getsockopt(fd, libc::IPPROTO_TCP, libc::TCP_NODELAY, (&mut on as *mut libc::c_int).cast(), &mut len) == 0 && on != 0 }
}

/// The process's TCP sockets whose local port is `port` (the listener and
/// every connection it accepted).
pub fn sockets_on_port(port: u16) -> Vec<libc::c_int> {
    let Ok(dir) = std::fs::read_dir("/proc/self/fd") else { return Vec::new() };
    dir.flatten().filter_map(|e| e.file_name().to_str().and_then(|s| s.parse::<libc::c_int>().ok())).filter(|fd| tcp_local_port(*fd) == Some(port)).collect()
}

/// Sets TCP_NODELAY on every TCP socket of the process on local port
/// `port`; returns how many now have it.
pub fn set_on_port(port: u16) -> usize {
    let on: libc::c_int = 1;
    sockets_on_port(port)
        .into_iter()
        // SAFETY: reads one c_int; on a socket that went away meanwhile it fails harmlessly.
        .filter(|fd| unsafe { libc::setsockopt(*fd, libc::IPPROTO_TCP, libc::TCP_NODELAY, (&on as *const libc::c_int).cast(), size_of::<libc::c_int>() as libc::socklen_t) } == 0)
        .count()
}
