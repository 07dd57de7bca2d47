"""How esdrl keeps what it writes: files whole or not at all, folders it owns, workers that
end with their parent.

    atomic      the one way a file is written (temporary, fsync, rename), checksums, videos
    failpoints  the named fault points the kill-at-every-write tests drive (SIGKILL, ENOSPC)
    outdir      output folders: which are esdrl's, which files in them it wrote, one run at a time
    lifetime    worker processes that stop with the process that started them
"""
