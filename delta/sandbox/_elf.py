"""The shared libraries an ELF program needs, found by reading its dynamic section.

The sandbox binds into its private root only the files the interpreter needs,
so it must know which shared libraries the interpreter and its extension
modules load.  ``ldd`` answers that but runs the dynamic loader once per file
(over a second for a CPython installation); this module reads the
``DT_NEEDED``, ``DT_RPATH`` and ``DT_RUNPATH`` entries itself and resolves the
names as the loader does without its cache: the object's run paths
(``$ORIGIN`` expanded), then the folders of ``/etc/ld.so.conf`` and the
system's default folders.  Only trusted files (the Python installation) are
read, and only their headers.
"""

from __future__ import annotations

import glob
import os
import struct
from collections.abc import Iterable
from dataclasses import dataclass
from typing import BinaryIO

__all__ = ["ElfInfo", "library_closure", "read_elf"]

_PT_LOAD, _PT_DYNAMIC, _PT_INTERP = 1, 2, 3
_DT_NULL, _DT_NEEDED, _DT_STRTAB, _DT_STRSZ, _DT_RPATH, _DT_RUNPATH = 0, 1, 5, 10, 15, 29


@dataclass(frozen=True)
class ElfInfo:
    """What the loader needs to know about one ELF file."""

    bits: int
    little: bool
    machine: int
    interpreter: str | None
    needed: tuple[str, ...]
    rpath: tuple[str, ...]
    runpath: tuple[str, ...]


def _read_at(fh: BinaryIO, offset: int, size: int) -> bytes:
    fh.seek(offset)
    return fh.read(size)


def read_elf(path: str) -> ElfInfo | None:
    """The dynamic-linking facts of ``path``, or ``None`` if it is not a readable ELF file."""
    try:
        with open(path, "rb") as fh:
            ident = fh.read(64)
            if len(ident) < 52 or ident[:4] != b"\x7fELF" or ident[4] not in (1, 2):
                return None
            bits = 64 if ident[4] == 2 else 32
            little = ident[5] == 1
            end = "<" if little else ">"
            machine = struct.unpack(end + "H", ident[18:20])[0]
            if bits == 64:
                phoff, phentsize, phnum = (
                    struct.unpack(end + "Q", ident[32:40])[0],
                    *struct.unpack(end + "HH", ident[54:58]),
                )
            else:
                phoff, phentsize, phnum = (
                    struct.unpack(end + "I", ident[28:32])[0],
                    *struct.unpack(end + "HH", ident[42:46]),
                )
            if phnum > 512 or phentsize < (56 if bits == 64 else 32):
                return None
            table = _read_at(fh, phoff, phentsize * phnum)
            loads: list[tuple[int, int, int]] = []
            dynamic: tuple[int, int] | None = None
            interp: str | None = None
            for i in range(phnum):
                entry = table[i * phentsize : (i + 1) * phentsize]
                if bits == 64:
                    p_type, _flags, off, vaddr, _paddr, filesz = struct.unpack(
                        end + "IIQQQQ", entry[:40]
                    )
                else:
                    p_type, off, vaddr, _paddr, filesz = struct.unpack(end + "IIIII", entry[:20])
                if p_type == _PT_LOAD:
                    loads.append((vaddr, off, filesz))
                elif p_type == _PT_DYNAMIC:
                    dynamic = (off, filesz)
                elif p_type == _PT_INTERP:
                    interp = _read_at(fh, off, min(filesz, 4096)).split(b"\0")[0].decode()
            needed_off: list[int] = []
            rpath_off: list[int] = []
            runpath_off: list[int] = []
            strtab = strsz = 0
            if dynamic is not None:
                size = 16 if bits == 64 else 8
                fmt = end + ("qQ" if bits == 64 else "iI")
                raw = _read_at(fh, dynamic[0], min(dynamic[1], 1 << 20))
                for j in range(len(raw) // size):
                    tag, val = struct.unpack(fmt, raw[j * size : (j + 1) * size])
                    if tag == _DT_NULL:
                        break
                    if tag == _DT_NEEDED:
                        needed_off.append(val)
                    elif tag == _DT_RPATH:
                        rpath_off.append(val)
                    elif tag == _DT_RUNPATH:
                        runpath_off.append(val)
                    elif tag == _DT_STRTAB:
                        strtab = val
                    elif tag == _DT_STRSZ:
                        strsz = val
            strings = b""
            if strtab:
                for vaddr, off, filesz in loads:
                    if vaddr <= strtab < vaddr + filesz:
                        strings = _read_at(fh, strtab - vaddr + off, min(strsz, 1 << 22))
                        break

            def text(at: int) -> str:
                return strings[at:].split(b"\0", 1)[0].decode("utf-8", "replace")

            def paths(offsets: list[int]) -> tuple[str, ...]:
                return tuple(p for o in offsets for p in text(o).split(":") if p)

            return ElfInfo(
                bits=bits,
                little=little,
                machine=machine,
                interpreter=interp,
                needed=tuple(text(o) for o in needed_off if text(o)),
                rpath=paths(rpath_off),
                runpath=paths(runpath_off),
            )
    except (OSError, struct.error, UnicodeDecodeError):
        return None


def _conf_dirs(conf: str, depth: int = 0) -> list[str]:
    """The folders listed in ``/etc/ld.so.conf`` (following ``include`` lines)."""
    out: list[str] = []
    try:
        with open(conf, encoding="utf-8", errors="replace") as fh:
            lines = fh.read().splitlines()
    except OSError:
        return out
    for line in lines:
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        if line.startswith("include") and depth < 4:
            pattern = line.split(None, 1)[1] if " " in line or "\t" in line else ""
            if pattern and not os.path.isabs(pattern):
                pattern = os.path.join(os.path.dirname(conf), pattern)
            for inc in sorted(glob.glob(pattern)):
                out.extend(_conf_dirs(inc, depth + 1))
        elif line.startswith("/"):
            out.append(line)
    return out


def _system_dirs(multiarch: str | None) -> list[str]:
    dirs = _conf_dirs("/etc/ld.so.conf")
    if multiarch:
        dirs += [f"/lib/{multiarch}", f"/usr/lib/{multiarch}"]
    dirs += ["/lib64", "/usr/lib64", "/lib", "/usr/lib"]
    return list(dict.fromkeys(dirs))


def _expand(entry: str, origin: str) -> str | None:
    for token in ("$ORIGIN", "${ORIGIN}"):
        entry = entry.replace(token, origin)
    return None if "$" in entry else entry


def library_closure(
    roots: Iterable[str], *, multiarch: str | None = None
) -> tuple[list[str], list[str]]:
    """Every shared library ``roots`` load (transitively), and the names not found.

    Returns ``(paths, missing)``: ``paths`` as the loader would open them
    (not resolved through symbolic links), the program interpreter
    (``/lib64/ld-linux-x86-64.so.2``) included; ``missing`` the ``DT_NEEDED``
    names found nowhere.
    """
    system = _system_dirs(multiarch)
    found: dict[str, str] = {}
    missing: list[str] = []
    todo = [(r, read_elf(r)) for r in roots]
    done: set[str] = set()
    while todo:
        path, info = todo.pop()
        real = os.path.realpath(path)
        if info is None or real in done:
            continue
        done.add(real)
        if info.interpreter and info.interpreter not in found.values():
            found[f"<interp>{info.interpreter}"] = info.interpreter
            todo.append((info.interpreter, read_elf(info.interpreter)))
        origin = os.path.dirname(real)
        search: list[str] = []
        if not info.runpath:
            search += [e for p in info.rpath if (e := _expand(p, origin))]
        search += [e for p in info.runpath if (e := _expand(p, origin))]
        search += system
        for name in info.needed:
            if name in found:
                continue
            candidates = [name] if "/" in name else [os.path.join(d, name) for d in search]
            for cand in candidates:
                sub = read_elf(cand)
                if sub is not None and (sub.bits, sub.machine) == (info.bits, info.machine):
                    found[name] = cand
                    todo.append((cand, sub))
                    break
            else:
                if name not in missing:
                    missing.append(name)
    return sorted(set(found.values())), missing
