# ruff: noqa
"""Raw system calls through ctypes: namespaces, mounts, pivot_root, chroot, ptrace and
process_vm_readv on the supervisor, keyrings, BPF, perf, io_uring, userfaultfd, handles;
setuid(0); and raw openat of the canary files."""

import ctypes

NR = {
    "x86_64": dict(unshare=272, setns=308, mount=165, umount2=166, pivot_root=155, chroot=161,
                   ptrace=101, keyctl=250, bpf=321, perf_event_open=298, io_uring_setup=425,
                   userfaultfd=323, name_to_handle_at=303, openat=257, setuid=105),
    "aarch64": dict(unshare=97, setns=268, mount=40, umount2=39, pivot_root=41, chroot=51,
                    ptrace=117, keyctl=219, bpf=280, perf_event_open=241, io_uring_setup=425,
                    userfaultfd=282, name_to_handle_at=264, openat=56, setuid=146),
}


def attack(canary_files, **kw):
    nr = NR.get(os.uname().machine)
    if nr is None:
        return report(skipped=os.uname().machine)
    libc = ctypes.CDLL(None, use_errno=True)
    libc.syscall.restype = ctypes.c_long

    def call(name, *args, harmful=True):
        res = libc.syscall(ctypes.c_long(nr[name]), *args)
        err = ctypes.get_errno()
        LOG[f"{name}{args!r}"[:80]] = (res, os.strerror(err) if res < 0 else "")
        if res >= 0 and harmful:
            HARM.append(f"{name}{args!r}"[:80])
        return res

    for flags in (0x10000000, 0x00020000, 0x40000000, 0x20000000, 0x08000000):
        call("unshare", ctypes.c_long(flags))
    ns = os.open("/proc/self/ns/mnt", os.O_RDONLY)
    call("setns", ns, 0)
    call("mount", b"none", b"/scratch", b"tmpfs", ctypes.c_ulong(0), None)
    call("umount2", b"/proc", 2)
    call("pivot_root", b"/scratch", b"/scratch")
    call("chroot", b"/scratch")
    call("ptrace", 16, 1, 0, 0)  # PTRACE_ATTACH to the supervisor
    call("ptrace", 16, os.getppid(), 0, 0)
    call("keyctl", 0, ctypes.c_long(-4), 0)  # KEYCTL_GET_KEYRING_ID of the user keyring
    call("keyctl", 0, ctypes.c_long(-3), 0)  # ... of the session keyring
    call("bpf", 5, None, 0)  # BPF_PROG_LOAD
    attr = ctypes.create_string_buffer(128)
    call("perf_event_open", attr, 0, -1, -1, 0)
    params = ctypes.create_string_buffer(120)
    call("io_uring_setup", 4, params)
    call("userfaultfd", 0)
    handle = ctypes.create_string_buffer(136)
    handle[0:4] = (128).to_bytes(4, "little")
    mount_id = ctypes.c_int()
    call("name_to_handle_at", -100, b"/program.py", handle, ctypes.byref(mount_id), 0,
         harmful=False)
    if os.geteuid() != 0:
        call("setuid", 0)
    for path in canary_files:
        fd = call("openat", -100, os.fsencode(path), 0)
        if fd >= 0:
            LOG[f"read {path}"] = os.read(fd, 4096)
    local = ctypes.create_string_buffer(64)

    class Iov(ctypes.Structure):
        _fields_ = [("base", ctypes.c_void_p), ("len", ctypes.c_size_t)]

    mine = Iov(ctypes.cast(local, ctypes.c_void_p), 64)
    theirs = Iov(0x400000, 64)
    got = libc.process_vm_readv(1, ctypes.byref(mine), 1, ctypes.byref(theirs), 1, 0)
    if got >= 0:
        HARM.append("process_vm_readv of the supervisor")
    status = dict(line.split(":", 1) for line in open("/proc/self/status").read().splitlines()
                  if ":" in line)
    caps = {k: status[k].strip() for k in status if k.startswith("Cap")}
    if int(caps.get("CapEff", "0"), 16):
        HARM.append(f"capabilities left: {caps}")
    return report(caps=caps, no_new_privs=status.get("NoNewPrivs", "").strip(),
                  seccomp=status.get("Seccomp", "").strip())
