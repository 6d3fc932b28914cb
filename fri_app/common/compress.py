"""The one gzip every .nii.gz fRI writes goes through, and the one gunzip it reads them with."""
from __future__ import annotations


def gzip_bytes(data: bytes) -> bytes:
    """gzip with ISA-L's deflate at level 1: a 35 MB 1 mm map in ~0.1 s where zlib's level 1
    takes ~0.75 s, at the same size (measured 6.80 vs 6.85 MB); any gzip reader reads it. No
    time stamp in the header: the same image gives the same bytes."""
    from isal import igzip

    return igzip.compress(data, compresslevel=1, mtime=0)


def gunzip_bytes(blob: bytes) -> bytes:
    """The data of gzip bytes, inflated by ISA-L: a 1 mm map (8.8 MB) in 0.07 s where Python's
    zlib takes 0.14 s, the same bytes."""
    from isal import igzip

    return igzip.decompress(blob)


def open_gzip(path):
    """A .gz file opened for reading, inflated by ISA-L (as :func:`gunzip_bytes`)."""
    from isal import igzip

    return igzip.open(path, "rb")
