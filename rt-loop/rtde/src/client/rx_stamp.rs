//! The kernel's receive stamps of the RTDE socket (`SO_TIMESTAMPNS`): switching them on,
//! finding one among `recvmsg`'s control messages, and the clocks to carry it over to
//! CLOCK_MONOTONIC. A loop paced by the robot measures its wake-up latency from them.

/// Nanoseconds on `clock` (CLOCK_MONOTONIC or CLOCK_REALTIME).
pub(super) fn clock_ns(clock: libc::clockid_t) -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; both clocks exist on every Linux.
    unsafe { libc::clock_gettime(clock, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Asks the kernel to stamp every received segment (`SO_TIMESTAMPNS`, CLOCK_REALTIME); the
/// stamps come with `recvmsg` as control messages. Refused, reads simply carry none.
pub(super) fn enable_rx_timestamps(fd: libc::c_int) {
    let on: libc::c_int = 1;
    // SAFETY: `fd` is an open socket and `on` a valid c_int of the size passed.
    unsafe {
        libc::setsockopt(
            fd,
            libc::SOL_SOCKET,
            libc::SO_TIMESTAMPNS,
            (&on as *const libc::c_int).cast::<libc::c_void>(),
            std::mem::size_of::<libc::c_int>() as libc::socklen_t,
        )
    };
}

/// The `SCM_TIMESTAMPNS` stamp (CLOCK_REALTIME, ns) among `msg`'s control messages, if any.
pub(super) fn rx_stamp_of(msg: &libc::msghdr) -> Option<u64> {
    // SAFETY: `msg` was filled by a successful recvmsg, so its control buffer holds
    // `msg_controllen` bytes of well-formed control messages that CMSG_FIRSTHDR/NXTHDR walk.
    unsafe {
        let mut c = libc::CMSG_FIRSTHDR(msg);
        while !c.is_null() {
            if (*c).cmsg_level == libc::SOL_SOCKET && (*c).cmsg_type == libc::SCM_TIMESTAMPNS {
                let ts = std::ptr::read_unaligned(libc::CMSG_DATA(c).cast::<libc::timespec>());
                return Some(ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64);
            }
            c = libc::CMSG_NXTHDR(msg, c);
        }
    }
    None
}
