//! What the test binaries share: spawning a child process that inherits no open file, and
//! digesting a dataset as h5py's reader is digested. Each binary uses part of it.
#![allow(dead_code)]

use std::process::Command;

/// Spawn `cmd` without the descriptors this process has open.
///
/// libhdf5 opens its files without `O_CLOEXEC` and takes an `flock` on each. The tests run in
/// parallel threads, so a child spawned while another thread has an HDF5 file open inherits that
/// descriptor, and with it the lock, which then lasts until the child exits (the lock belongs to
/// the open file, not to the process that closed its copy). An h5py in that child or in another
/// one, or this process, opening the file again then fails with `unable to lock file` (errno
/// 11, `BlockingIOError` in Python). So before the child execs, every descriptor above stderr is
/// marked close-on-exec (`close_range(3, ~0, CLOSE_RANGE_CLOEXEC)`, or `fcntl` on each
/// descriptor below 65,536 where the kernel lacks it); what `Command` itself set up (stdio, and
/// its own close-on-exec status pipe) is unchanged.
#[cfg(unix)]
pub fn no_inherited_files(cmd: &mut Command) -> &mut Command {
    use std::os::unix::process::CommandExt;
    // SAFETY: the hook runs in the forked child before exec and only makes system calls
    // (`syscall`, `fcntl`), which are async-signal-safe; it allocates nothing and takes no lock.
    unsafe {
        cmd.pre_exec(|| {
            cloexec_above_stderr();
            Ok(())
        })
    }
}

#[cfg(not(unix))]
pub fn no_inherited_files(cmd: &mut Command) -> &mut Command {
    cmd
}

#[cfg(unix)]
fn cloexec_above_stderr() {
    use std::ffi::c_int;
    unsafe extern "C" {
        fn fcntl(fd: c_int, cmd: c_int, ...) -> c_int;
    }
    const F_GETFD: c_int = 1;
    const F_SETFD: c_int = 2;
    const FD_CLOEXEC: c_int = 1;
    #[cfg(target_os = "linux")]
    {
        use std::ffi::{c_long, c_uint};
        unsafe extern "C" {
            fn syscall(number: c_long, ...) -> c_long;
        }
        // close_range(2) has number 436 on every architecture (Linux 5.9; the flag since 5.11).
        const SYS_CLOSE_RANGE: c_long = 436;
        const CLOSE_RANGE_CLOEXEC: c_uint = 1 << 2;
        // SAFETY: a plain system call on integers.
        let done = unsafe {
            syscall(
                SYS_CLOSE_RANGE,
                3 as c_uint,
                c_uint::MAX,
                CLOSE_RANGE_CLOEXEC,
            )
        };
        if done == 0 {
            return;
        }
    }
    for fd in 3..65_536 {
        // SAFETY: F_GETFD and F_SETFD on a descriptor that is not open only fail (EBADF).
        unsafe {
            let flags = fcntl(fd, F_GETFD);
            if flags >= 0 && flags & FD_CLOEXEC == 0 {
                fcntl(fd, F_SETFD, flags | FD_CLOEXEC);
            }
        }
    }
}

/// What bco read of a CartPole-v1 dataset, digested as `tools/minari_interop.py`'s
/// `h5py_digest` digests what h5py reads (the flips and truncations fixtures' verdicts).
pub fn h5py_digest(ds: &bco_demos::Dataset) -> String {
    fn put<T: Copy, const N: usize>(bytes: &mut Vec<u8>, values: &[T], le: impl Fn(T) -> [u8; N]) {
        bytes.extend_from_slice(&(values.len() as u64).to_le_bytes());
        values.iter().for_each(|&v| bytes.extend_from_slice(&le(v)));
    }
    let mut bytes = Vec::new();
    for e in &ds.episodes {
        put(&mut bytes, &e.observations, f32::to_le_bytes);
        let actions: Vec<i64> = match &e.actions {
            Some(bco_demos::Actions::Discrete(a)) => a.iter().map(|&x| x as i64).collect(),
            // All -1 in the file: placeholders, which bco reads as no actions.
            None => vec![-1; e.len()],
            Some(other) => panic!("CartPole's actions are Discrete: {other:?}"),
        };
        put(&mut bytes, &actions, i64::to_le_bytes);
        put(&mut bytes, &e.rewards, f64::to_le_bytes);
        for flags in [&e.terminations, &e.truncations] {
            put(&mut bytes, flags, |x| [u8::from(x)]);
        }
        bytes.extend_from_slice(&e.seed.map_or([0xff; 8], u64::to_le_bytes));
    }
    bco_demos::checksum::sha256_hex(&bytes)
}
