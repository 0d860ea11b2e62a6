"""Issue 17 items 3, 5, 6 reproduced: Shoot.load on each file kind of the issue, Shoot.save onto
targets that are not regular files; prints what happened and how long it took.

    ./dev py scripts/state_file_repro.py
    PYTHONPATH=/path/to/old/checkout ./dev py scripts/state_file_repro.py   # "before" (run it
    from outside the checkout, e.g. cd /tmp, so that PYTHONPATH decides)

Needs mkfifo and mknod (root or CAP_MKNOD for the device node; skipped otherwise).
"""
import io, os, shutil, stat, tempfile, time, threading, zipfile
import numpy as np
from numpy.lib import format as npy_format
import morphorod_core
from morphorod_core import Shoot, ShootParams
print("morphorod_core from", os.path.dirname(morphorod_core.__file__))
tmp = tempfile.mkdtemp()
s = Shoot(ShootParams.paper_growing(), n_elements=12); s.advance(6 * 3600.0)
good = os.path.join(tmp, "good.npz"); s.save(good)
raw = open(good, "rb").read()
d = dict(np.load(good))
def p(name): return os.path.join(tmp, name)
open(p("empty.npz"), "wb").close()
open(p("trunc.npz"), "wb").write(raw[:len(raw) // 2])
os.mkdir(p("dir.npz"))
os.symlink(p("loop2"), p("loop1")); os.symlink(p("loop1"), p("loop2"))
np.save(p("one.npy"), np.zeros(3))
open(p("text.npz"), "w").write("hello\n")
fh = io.BytesIO(); npy_format.write_array_header_1_0(fh, {"descr": "<f8", "fortran_order": False, "shape": (2**37, 3)})
with zipfile.ZipFile(p("tib.npz"), "w") as zf:
    for k, v in d.items():
        b = io.BytesIO(); np.save(b, v); zf.writestr(k + ".npy", fh.getvalue() + bytes(8) if k == "m" else b.getvalue())
np.savez(p("missing.npz"), **{k: v for k, v in d.items() if k != "q"})
np.savez(p("dtype.npz"), **{**d, "q": d["q"].astype(np.float32)})
np.savez(p("reduced.npz"), **{**d, "kin.reduced": np.True_})
np.savez(p("reduced_nan.npz"), **{**d, "kin.reduced": np.float64(np.nan)})
os.mkfifo(p("x.fifo"))
for name in ["empty.npz", "trunc.npz", "dir.npz", "loop1", "one.npy", "text.npz", "tib.npz",
             "missing.npz", "dtype.npz", "reduced.npz", "reduced_nan.npz", "x.fifo"]:
    out = {}
    def run():
        t0 = time.perf_counter()
        try:
            sh = Shoot.load(p(name)); out["r"] = f"LOADED (length {sh.length:.4f} m" + (
                f", after 1 h {(sh.advance(3600) and 0) or sh.length:.4f} m)" if name.startswith("reduced") else ")")
        except BaseException as exc:
            out["r"] = f"{type(exc).__name__}: {str(exc).replace(tmp + '/', '')[:110]}"
        out["t"] = time.perf_counter() - t0
    th = threading.Thread(target=run, daemon=True); th.start(); th.join(3.0)
    if th.is_alive():
        os.close(os.open(p(name), os.O_WRONLY | os.O_NONBLOCK)); th.join(5.0)
        out["r"] = "BLOCKED > 3 s (unblocked by a writer), then " + out.get("r", "?")
    print(f"load {name:16s} {out.get('t', float('nan')) * 1e3:8.1f} ms  {out['r']}")
targets = ["link.npz", "dir.npz", "x.fifo"]
try:
    os.mknod(p("dev"), 0o666 | stat.S_IFCHR, os.makedev(1, 3))  # what /dev/null is
    targets.insert(0, "dev")
except OSError:
    print("save dev: skipped (mknod needs CAP_MKNOD)")
target = p("target.npz"); open(target, "w").write("mine"); os.symlink(target, p("link.npz"))
for name in targets:
    def reader():  # a save into a FIFO blocks until a reader opens it: give it one
        try:
            os.close(os.open(p("x.fifo"), os.O_RDONLY | os.O_NONBLOCK))
        except OSError:
            pass
    timer = threading.Timer(3.0, reader)
    if name == "x.fifo":
        timer.start()
    t0 = time.perf_counter()
    try:
        s.save(p(name)); r = "saved"
    except BaseException as exc:
        r = f"{type(exc).__name__}: {str(exc).replace(tmp + '/', '')[:90]}"
    timer.cancel()
    r += f" ({(time.perf_counter() - t0) * 1e3:.1f} ms)"
    kind = os.lstat(p(name)).st_mode
    now = ("char device" if stat.S_ISCHR(kind) else "symlink" if stat.S_ISLNK(kind) else
           "dir" if stat.S_ISDIR(kind) else "FIFO" if stat.S_ISFIFO(kind) else "REGULAR FILE")
    print(f"save {name:9s} -> {r}; now {now}"
          + (f", target holds {open(target, 'rb').read()[:4]!r}" if name == "link.npz" else ""))
try:  # the node's writer (morphorod_ros.shoot_node.save_atomically; the core's now)
    from morphorod_ros.shoot_node import save_atomically
except ImportError as exc:
    print("node save_atomically: not importable:", exc)
    save_atomically = None
if save_atomically is not None:
    os.mkfifo(p("node.fifo"))
    os.symlink(target, p("node_link.npz"))
    names = ["node.fifo", "node_link.npz"]
    try:
        os.mknod(p("node_dev"), 0o666 | stat.S_IFCHR, os.makedev(1, 3))
        names.insert(0, "node_dev")
    except OSError:
        pass
    for name in names:
        try:
            save_atomically(s, p(name))
            r = "saved"
        except BaseException as exc:
            r = f"{type(exc).__name__}: {str(exc).replace(tmp + '/', '')[:70]}"
        kind = os.lstat(p(name)).st_mode
        now = ("char device" if stat.S_ISCHR(kind) else "symlink" if stat.S_ISLNK(kind) else
               "FIFO" if stat.S_ISFIFO(kind) else "REGULAR FILE")
        print(f"node save {name:13s} -> {r}; now {now}")
leftovers = [n for n in os.listdir(tmp) if ".tmp-" in n]
print("temporaries left:", leftovers or "none")
shutil.rmtree(tmp)
