"""What a store's write-ahead log held when a process claimed the data directory.

SQLite deletes the ``-wal`` file when its last connection closes cleanly (after checkpointing it),
so a WAL with frames at the moment a process claims the data directory is what a crash (kill -9,
the OOM killer, a power loss) left. SQLite replays it silently on open; this module reads it first
and says what the replay will keep and what it will drop, so a server can report it.

The format and the validity rule are SQLite's "Database File Format", section 4 "The
Write-Ahead Log" (https://www.sqlite.org/fileformat2.html#the_write_ahead_log), and its 4.3
"Checksum Algorithm": a 32-byte header (magic 0x377f0682/3, version, page size, checkpoint
sequence, two salts, a checksum of its first 24 bytes), then frames of a 24-byte header (page
number, database size in pages after a commit or 0, the two salts, a cumulative checksum over the
frame header's first 8 bytes and the page) and the page. "A frame is considered valid if and only
if ... the salt-1 and salt-2 values in the frame-header match salt values in the wal-header [and]
the checksum values in the final 8 bytes of the frame-header exactly match the checksum computed
consecutively" over every frame before it; recovery keeps the valid frames up to the last valid
commit frame, and everything after it is ignored. So:

- frames kept up to the last valid commit: committed transactions SQLite recovers;
- valid frames after it without a commit: a transaction the crash cut short (never committed:
  nothing a client was told succeeded is lost);
- frames of the current salts after a frame that fails its checksum, among them a commit: a
  committed transaction dropped because the WAL is damaged (a torn or corrupted write) — what
  made a finished run come back ``interrupted``. A header whose own checksum fails loses the
  whole WAL.

Frames with other salts are left from before the WAL was last reset (restarted from its
beginning after a checkpoint) and were already checkpointed: not counted.
"""
from __future__ import annotations

import struct
from pathlib import Path
from typing import NamedTuple, TypedDict

WAL_HEADER_BYTES = 32
FRAME_HEADER_BYTES = 24
MAGIC = (0x377F0682, 0x377F0683)  # the low bit says the checksum reads words big-endian


class WalReport(TypedDict):
    """What the WAL held (see the module docstring for what each count means)."""

    recovered_wal: bool       # a crash left committed frames that SQLite replays
    wal_bytes: int
    header_valid: bool
    frames: int               # frames of the current salts
    frames_recovered: int     # up to and with the last valid commit frame
    commits_recovered: int
    frames_dropped: int       # of the current salts, after the last valid commit
    commits_dropped: int      # commit frames among them: committed work lost to a damaged WAL
    detail: str


def _checksum(data: bytes, big_endian: bool, s0: int = 0, s1: int = 0) -> tuple[int, int]:
    """SQLite's WAL checksum over ``data`` (a multiple of 8 bytes), continuing from (s0, s1)."""
    words = struct.unpack(f"{'>' if big_endian else '<'}{len(data) // 4}I", data)
    mask = 0xFFFFFFFF
    for i in range(0, len(words), 2):
        s0 = (s0 + words[i] + s1) & mask
        s1 = (s1 + words[i + 1] + s0) & mask
    return s0, s1


class _Header(NamedTuple):
    big_endian: bool
    page_size: int
    salts: tuple[int, int]
    checksum: tuple[int, int]
    valid: bool  # its own checksum holds


def _header(data: bytes) -> _Header | None:
    magic, _version, page_size, _seq, salt1, salt2, c1, c2 = struct.unpack(">8I", data[:WAL_HEADER_BYTES])
    if magic not in MAGIC or not 512 <= page_size <= 65536 or page_size & (page_size - 1):
        return None
    big = magic == MAGIC[1]
    return _Header(big, page_size, (salt1, salt2), (c1, c2), _checksum(data[:24], big) == (c1, c2))


def _scan(data: bytes, h: _Header) -> tuple[int, int, int, int]:
    """Frames of the current salts, frames up to the last valid commit, commits kept, commits
    after the first frame that fails its checksum."""
    frame_bytes = FRAME_HEADER_BYTES + h.page_size
    s0, s1 = h.checksum
    current = recovered = commits_kept = commits_lost = 0
    chain_ok = h.valid
    for off in range(WAL_HEADER_BYTES, len(data) - frame_bytes + 1, frame_bytes):
        fh = data[off:off + FRAME_HEADER_BYTES]
        _pgno, commit, salt1, salt2, f1, f2 = struct.unpack(">6I", fh)
        if h.valid and (salt1, salt2) != h.salts:
            if chain_ok:  # the rest is from before the last reset (or garbage): SQLite stops here
                break
            continue
        current += 1
        if chain_ok:
            s0, s1 = _checksum(fh[:8], h.big_endian, s0, s1)
            s0, s1 = _checksum(data[off + FRAME_HEADER_BYTES:off + frame_bytes], h.big_endian, s0, s1)
            chain_ok = (s0, s1) == (f1, f2)
            if chain_ok:
                if commit:
                    recovered, commits_kept = current, commits_kept + 1
                continue
        # a broken header: its salts cannot be trusted, so every frame counts; what looks like a commit is lost
        commits_lost += bool(commit)
    return current, recovered, commits_kept, commits_lost


def inspect_wal(wal_path: Path | str) -> WalReport | None:
    """The report of the WAL at ``wal_path``; None when there is none or it holds no frame (a
    clean stop, or a WAL that SQLite had just reset)."""
    try:
        data = Path(wal_path).read_bytes()
    except (FileNotFoundError, IsADirectoryError):
        return None
    if len(data) < WAL_HEADER_BYTES + FRAME_HEADER_BYTES:
        return None
    h = _header(data)
    if h is None:
        return _report(len(data), False, 0, 0, 0, 0, 0, "the WAL's header is not a WAL header: SQLite ignores "
                                                        "the whole file")
    current, recovered, commits_kept, commits_lost = _scan(data, h)
    if current == 0:
        return None
    dropped = current - recovered
    parts = []
    if recovered:
        parts.append(f"{commits_kept} committed transaction(s) ({recovered} frames) recovered")
    if commits_lost:
        why = "its header's checksum fails" if not h.valid else "a frame's checksum fails"
        parts.append(f"{commits_lost} committed transaction(s) DROPPED because the WAL is damaged ({why}): "
                     "runs or trials stored just before the crash may be missing, and runs finished then "
                     "may show as interrupted")
    elif dropped:
        parts.append(f"{dropped} frame(s) of a transaction the crash cut short discarded (never committed)")
    return _report(len(data), h.valid, current, recovered, commits_kept, dropped, commits_lost, "; ".join(parts))


def _report(wal_bytes: int, header_valid: bool, frames: int, recovered: int, commits_recovered: int,
            dropped: int, commits_dropped: int, detail: str) -> WalReport:
    return WalReport(recovered_wal=recovered > 0, wal_bytes=wal_bytes, header_valid=header_valid, frames=frames,
                     frames_recovered=recovered, commits_recovered=commits_recovered, frames_dropped=dropped,
                     commits_dropped=commits_dropped, detail=detail)
