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
from typing import TypedDict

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


def inspect_wal(wal_path: Path | str) -> WalReport | None:
    """The report of the WAL at ``wal_path``; None when there is none or it holds no frame (a
    clean stop, or a WAL that SQLite had just reset)."""
    path = Path(wal_path)
    try:
        data = path.read_bytes()
    except (FileNotFoundError, IsADirectoryError):
        return None
    if len(data) < WAL_HEADER_BYTES + FRAME_HEADER_BYTES:
        return None
    magic, _version, page_size, _seq, salt1, salt2, c1, c2 = struct.unpack(">8I", data[:WAL_HEADER_BYTES])
    big = magic == MAGIC[1]
    header_valid = (magic in MAGIC and 512 <= page_size <= 65536 and page_size & (page_size - 1) == 0
                    and _checksum(data[:24], big) == (c1, c2))
    if magic not in MAGIC or not 512 <= page_size <= 65536:
        return _report(len(data), False, 0, 0, 0, 0, 0,
                       "the WAL's header is not a WAL header: SQLite ignores the whole file")
    frame_bytes = FRAME_HEADER_BYTES + page_size
    n_frames = (len(data) - WAL_HEADER_BYTES) // frame_bytes
    s0, s1 = (c1, c2)
    valid_through = 0     # frames whose checksum chain holds
    recovered = commits_recovered = 0
    current = dropped_commits = 0
    chain_ok = header_valid
    for k in range(n_frames):
        off = WAL_HEADER_BYTES + k * frame_bytes
        fh = data[off:off + FRAME_HEADER_BYTES]
        _pgno, commit, f_salt1, f_salt2, f1, f2 = struct.unpack(">6I", fh)
        if (f_salt1, f_salt2) != (salt1, salt2):
            if chain_ok:  # the rest is from before the last reset (or garbage): SQLite stops here
                break
            continue
        current += 1
        if chain_ok:
            s0, s1 = _checksum(fh[:8], big, s0, s1)
            s0, s1 = _checksum(data[off + FRAME_HEADER_BYTES:off + frame_bytes], big, s0, s1)
            if (s0, s1) == (f1, f2):
                valid_through = k + 1
                if commit:
                    recovered, commits_recovered = valid_through, commits_recovered + 1
                continue
            chain_ok = False
        if commit:
            dropped_commits += 1
    if not header_valid:
        # a broken header: the salts cannot be trusted either; count what looks like commits
        dropped_commits = sum(1 for k in range(n_frames) if struct.unpack(
            ">I", data[WAL_HEADER_BYTES + k * frame_bytes + 4:WAL_HEADER_BYTES + k * frame_bytes + 8])[0])
        current = n_frames
    if current == 0:
        return None
    dropped = current - recovered
    parts = []
    if recovered:
        parts.append(f"{commits_recovered} committed transaction(s) ({recovered} frames) recovered")
    if dropped_commits:
        why = "its header's checksum fails" if not header_valid else "a frame's checksum fails"
        parts.append(f"{dropped_commits} committed transaction(s) DROPPED because the WAL is damaged ({why}): "
                     "runs or trials stored just before the crash may be missing, and runs finished then "
                     "may show as interrupted")
    elif dropped:
        parts.append(f"{dropped} frame(s) of a transaction the crash cut short discarded (never committed)")
    return _report(len(data), header_valid, current, recovered, commits_recovered, dropped, dropped_commits,
                   "; ".join(parts))


def _report(wal_bytes: int, header_valid: bool, frames: int, recovered: int, commits_recovered: int,
            dropped: int, commits_dropped: int, detail: str) -> WalReport:
    return WalReport(recovered_wal=recovered > 0, wal_bytes=wal_bytes, header_valid=header_valid, frames=frames,
                     frames_recovered=recovered, commits_recovered=commits_recovered, frames_dropped=dropped,
                     commits_dropped=commits_dropped, detail=detail)
