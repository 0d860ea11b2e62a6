"""State files (issue 17, items 2-6): saved only to regular files or new names, atomically and
without leftovers; read only from regular files, member by member with each header checked
before its data; every field checked; one StateFileError naming the path once."""

import io
import os
import socket
import stat
import threading
import time
import tracemalloc
import warnings
import zipfile
from pathlib import Path

import numpy as np
import pytest
from numpy.lib import format as npy_format

from morphorod_core import MorphorodError, Shoot, ShootParams, StateFileError
from morphorod_core import state_file

HOUR = 3600.0
DATA = Path(__file__).parent / "data"


@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    """A growing shoot's state after one hour (with a light): (path, its members)."""
    shoot = Shoot(ShootParams.paper_growing(), n_elements=12)
    shoot.set_light((1.0, 0.0, 0.0))
    shoot.advance(HOUR)
    path = tmp_path_factory.mktemp("good") / "good.npz"
    shoot.save(path)
    with np.load(path) as data:
        return path, {k: data[k] for k in data.files}


def members_of(path):
    with np.load(path) as data:
        return {k: data[k] for k in data.files}


def npy_bytes(array=None, header=None, data=b""):
    """A .npy member: an array's, or a crafted header dict with the given data bytes."""
    fh = io.BytesIO()
    if header is None:
        npy_format.write_array(fh, np.asarray(array), allow_pickle=False)
    else:
        npy_format.write_array_header_1_0(fh, header)
        fh.write(data)
    return fh.getvalue()


def write_zip(path, members, compression=zipfile.ZIP_STORED):
    """An npz from {name: array or .npy bytes} (names without .npy; a list may repeat one)."""
    items = members if isinstance(members, list) else list(members.items())
    with warnings.catch_warnings(), zipfile.ZipFile(path, "w", compression=compression) as zf:
        warnings.simplefilter("ignore")  # "Duplicate name": wanted here
        for name, value in items:
            zf.writestr(name + ".npy", value if isinstance(value, bytes) else npy_bytes(value))
    return path


def refused(path, match):
    """Shoot.load(path) refuses with a StateFileError naming the path once and matching."""
    with pytest.raises(StateFileError, match=match) as exc:
        Shoot.load(path)
    message = str(exc.value)
    assert message.count(str(path)) == 1, message
    assert "allow_pickle" not in message and "unsafe" not in message
    assert isinstance(exc.value, MorphorodError) and isinstance(exc.value, ValueError)
    return message


# ---------------------------------------------------------------- reading: what the file is
def test_the_saved_test_data_load_bit_for_bit():
    for name in ("state_format2", "paper_growing_flat_valley_fold",
                 "paper_growing_hanging_valley"):
        raw = members_of(DATA / f"{name}.npz")
        arrays = Shoot.load(DATA / f"{name}.npz")._state_arrays()
        for key, value in raw.items():
            if key in ("format", "params", "last_solve"):
                continue
            assert arrays[key].dtype == value.dtype and arrays[key].tobytes() == value.tobytes()
        ls = raw["last_solve"]
        assert np.array_equal(arrays["last_solve"][:ls.size], ls)


def test_an_empty_file_a_directory_and_a_missing_file_are_named(tmp_path):
    (tmp_path / "empty.npz").write_bytes(b"")
    refused(tmp_path / "empty.npz", "is empty")
    (tmp_path / "dir.npz").mkdir()
    refused(tmp_path / "dir.npz", "is a directory")
    refused(tmp_path / "none.npz", "no such file")


def test_a_truncated_zip_a_text_file_and_a_single_npy_are_named(tmp_path, saved):
    raw = saved[0].read_bytes()
    (tmp_path / "half.npz").write_bytes(raw[:len(raw) // 2])
    refused(tmp_path / "half.npz", "not a zip archive")
    (tmp_path / "tail.npz").write_bytes(raw[:-10])  # the end record cut
    refused(tmp_path / "tail.npz", "not a zip archive|damaged")
    (tmp_path / "text.npz").write_text("t = 3600\nq = 1 0 0 0\n")
    refused(tmp_path / "text.npz", "not a zip archive")
    np.save(tmp_path / "one.npy", np.zeros(3))
    refused(tmp_path / "one.npy", r"single \.npy array")


def test_a_symlink_loop_is_named_and_a_symlink_to_a_state_file_is_read(tmp_path, saved):
    os.symlink(tmp_path / "b.npz", tmp_path / "a.npz")
    os.symlink(tmp_path / "a.npz", tmp_path / "b.npz")
    refused(tmp_path / "a.npz", "symlink loop")
    os.symlink(saved[0], tmp_path / "latest.npz")
    assert Shoot.load(tmp_path / "latest.npz").t == HOUR


def test_a_fifo_is_refused_at_once_without_blocking(tmp_path):
    fifo = tmp_path / "x.fifo"
    os.mkfifo(fifo)
    out = {}

    def load():
        try:
            Shoot.load(fifo)
        except Exception as exc:  # noqa: BLE001 - inspected below
            out["exc"] = exc

    worker = threading.Thread(target=load, daemon=True)
    worker.start()
    worker.join(5.0)
    if worker.is_alive():  # unblock the reader, then fail
        fd = os.open(fifo, os.O_WRONLY | os.O_NONBLOCK)
        os.close(fd)
        pytest.fail("Shoot.load blocked on a FIFO")
    assert isinstance(out["exc"], StateFileError) and "FIFO" in str(out["exc"])


def test_a_socket_is_refused(tmp_path):
    path = tmp_path / "s.sock"
    with socket.socket(socket.AF_UNIX) as sock:
        try:
            sock.bind(str(path))
        except OSError:
            pytest.skip("no unix sockets here")
        refused(path, "is a socket")


# ---------------------------------------------------------------- reading: members and headers
def test_unknown_duplicate_and_missing_members_are_refused(tmp_path, saved):
    d = dict(saved[1])
    refused(write_zip(tmp_path / "extra.npz", {**d, "evil": np.zeros(3)}), "'evil.npy'.*not a member")
    refused(write_zip(tmp_path / "dup.npz", list(d.items()) + [("t", d["t"])]), "'t' twice")
    del d["kin.reduced"]
    refused(write_zip(tmp_path / "missing.npz", d), "missing 'kin.reduced'")
    refused(write_zip(tmp_path / "noformat.npz", {"x": np.zeros(3)}), "not a morphorod state")


@pytest.mark.parametrize("key, value, match", [
    ("t", np.array(3600, dtype=np.int32), "'t' must be float64"),
    ("q", lambda d: d["q"].astype(np.float32), "'q' must be float64"),
    ("kin.reduced", np.float64(np.nan), "'kin.reduced' must be bool"),
    ("has_prev", np.array("yes"), "'has_prev' must be bool"),
    ("params", np.array([1.0]), "'params' must be text"),
    ("sigma", lambda d: d["sigma"][:, None], "'sigma' must have 1 dimension"),
    ("m", lambda d: d["m"][:, :2], r"'m' must have shape \(n1, 3\)"),
    ("statoliths", np.tile([0.0, 0.0, 1.0], (5, 1)), "inconsistent with the other members"),
    ("light", np.array([1.0, 0.0]), "'light' must be a 3-vector or empty"),
])
def test_a_member_with_a_wrong_dtype_or_shape_is_refused_by_its_header(tmp_path, saved, key,
                                                                       value, match):
    value = value(saved[1]) if callable(value) else value
    refused(write_zip(tmp_path / "bad.npz", {**saved[1], key: value}), match)


def test_an_object_array_is_refused_without_unpickling(tmp_path, saved):
    header = {"descr": "|O", "fortran_order": False, "shape": (3,)}
    refused(write_zip(tmp_path / "pickle.npz", {**saved[1], "m": npy_bytes(
        header=header, data=b"\x80\x04N.")}), "'m' must be float64")


def test_a_header_claiming_tebibytes_is_refused_before_any_allocation(tmp_path, saved):
    header = {"descr": "<f8", "fortran_order": False, "shape": (2**38, 3)}  # 6 TiB
    bad = write_zip(tmp_path / "tib.npz", {**saved[1], "m": npy_bytes(header=header,
                                                                        data=b"\0" * 64)})
    tracemalloc.start()
    try:
        refused(bad, r"'m'.*(header claims|out of|inconsistent)")
        assert tracemalloc.get_traced_memory()[1] < 8 << 20
    finally:
        tracemalloc.stop()


def test_a_zip_bomb_member_is_refused_in_milliseconds(tmp_path, saved, monkeypatch):
    """The issue's 1.5 MB file holding a 1.5 GB zero member, scaled down: a member larger than
    the cap is refused from the zip directory; a highly compressed large one as a bomb."""
    d = saved[1]
    n_active = d["statoliths"].shape[0]
    big = np.zeros((40_000, n_active, 3))  # 11 MB of zeros, 11 kB deflated
    bomb = write_zip(tmp_path / "bomb.npz", {**d, "hist.vertical.values": big},
                     compression=zipfile.ZIP_DEFLATED)
    assert bomb.stat().st_size < 200_000
    monkeypatch.setattr(state_file, "MAX_STATE_BYTES", 4 << 20)
    tracemalloc.start()
    start = time.perf_counter()
    try:
        refused(bomb, r"hold \d+ MiB, more than any state")
        took = time.perf_counter() - start
        assert tracemalloc.get_traced_memory()[1] < 4 << 20
    finally:
        tracemalloc.stop()
    assert took < 0.5
    monkeypatch.setattr(state_file, "MAX_STATE_BYTES", 1 << 30)
    monkeypatch.setattr(state_file, "_BOMB_BYTES", 1 << 20)
    refused(bomb, "expands")


def test_a_member_whose_data_disagree_with_its_header_is_refused(tmp_path, saved):
    header = {"descr": "<f8", "fortran_order": False, "shape": saved[1]["m"].shape}
    refused(write_zip(tmp_path / "short.npz", {**saved[1], "m": npy_bytes(
        header=header, data=b"\0" * 80)}), "header claims")


def test_a_corrupted_member_fails_its_crc(tmp_path, saved):
    raw = bytearray(saved[0].read_bytes())
    at = raw.find(b"\x93NUMPY", raw.find(b"q.npy"))
    raw[at + 200] ^= 0xFF  # inside q's data
    (tmp_path / "crc.npz").write_bytes(bytes(raw))
    refused(tmp_path / "crc.npz", "damaged|CRC")


def test_too_many_zip_entries_are_refused_before_they_are_parsed(tmp_path):
    with zipfile.ZipFile(tmp_path / "many.npz", "w") as zf:
        for i in range(200):
            zf.writestr(f"m{i}.npy", b"")
    refused(tmp_path / "many.npz", "lists 200 members")


# ---------------------------------------------------------------- reading: values (item 6)
@pytest.fixture(scope="module")
def six_hours(tmp_path_factory):
    """A growing shoot saved at t = 21,600 s (the issue's file)."""
    shoot = Shoot(ShootParams.paper_growing(), n_elements=12)
    shoot.advance(6 * HOUR)
    path = tmp_path_factory.mktemp("six") / "six.npz"
    shoot.save(path)
    return path, members_of(path)


@pytest.mark.parametrize("key, value, match", [
    ("kin.reduced", np.True_, "'kin.reduced' = True disagrees with .*'reduced_model'"),
    ("kin.reduced", np.float64(np.nan), "'kin.reduced' must be bool"),
    ("kin.length0", np.float64(0.05), "'kin.length0' = 0.05 disagrees"),
    ("kin.zone_length", np.float64(np.nan), "'kin.zone_length' must be finite"),
    ("kin.profile", np.array("bell"), "'kin.profile' = 'bell' disagrees"),
    ("kin.clock.growth_times", np.array([1000.0]), "'kin.clock.growth_times.*' = 1000.0 disagrees"),
    ("kin.clock.growth_times", np.array([-1.0]), "'kin.clock.growth_times' must lie in"),
    ("kin.clock.times", np.array([5.0]), "'kin.clock.times' must increase from 0"),
    ("kin.clock.thetas", np.array([0.5]), "'kin.clock.times' must increase from 0.*thetas"),
    ("hist.gravitropism.horizon", np.float64(60.0), "'hist.gravitropism.horizon' = 60.0"),
    ("hist.vertical.horizon", np.float64(-1.0), "'hist.vertical.horizon' must be in"),
    ("last_solve", np.array([1.5, 1e-11, 1.0, 1e-3]), "iterations must be a count"),
    ("last_solve", np.array([1.0, 1e-11, 0.5, 1e-3]), "flag 2 must be 0 or 1"),
    ("last_solve", np.array([1.0, -1.0, 1.0, 1e-3]), "residual.*must be >= 0"),
    ("steps", np.int64(-1), "'steps' must be an integer >= 0"),
    ("n_initial", np.int64(1), "'n_initial' must be an element count"),
    ("lamps.intensities", np.array([1.0]), r"inconsistent with the other members \(lamp count 0"),
    ("has_prev", np.False_, "'prev_\\*' states are present but 'has_prev' is false"),
])
def test_every_field_is_checked_against_the_parameters(tmp_path, six_hours, key, value, match):
    refused(write_zip(tmp_path / "bad.npz", {**six_hours[1], key: value}), match)
    assert Shoot.load(six_hours[0]).t == 6 * HOUR  # the untouched file loads


def test_a_crafted_reduced_flag_cannot_freeze_a_growing_shoot(tmp_path, six_hours):
    """Issue 17 item 6: kin.reduced = True in a growing file made its length jump and stop."""
    good = Shoot.load(six_hours[0])
    for value in (np.True_, np.float64(np.nan), np.float64(1.0)):
        refused(write_zip(tmp_path / "reduced.npz", {**six_hours[1], "kin.reduced": value}),
                "kin.reduced")
    length = good.length
    good.advance(HOUR)
    assert good.length > length


def test_the_reduced_model_keeps_every_element_active(tmp_path):
    shoot = Shoot(ShootParams.paper_constant(), n_elements=8)
    shoot.advance(600.0)
    shoot.save(tmp_path / "c.npz")
    d = members_of(tmp_path / "c.npz")
    cut = {k: (v[1:] if k == "statoliths" or k.startswith("w.") else v[:, 1:]
               if k.endswith(".values") else v)
           for k, v in d.items()}
    refused(write_zip(tmp_path / "cut.npz", cut), "keeps every element active")


# ---------------------------------------------------------------- writing (item 3)
def test_save_refuses_what_is_not_a_regular_file_or_a_new_name(tmp_path, saved):
    shoot = Shoot.load(saved[0])
    (tmp_path / "dir").mkdir()
    fifo = tmp_path / "x.fifo"
    os.mkfifo(fifo)
    target = tmp_path / "target.npz"
    target.write_bytes(b"mine")
    link = tmp_path / "link.npz"
    os.symlink(target, link)
    dangling = tmp_path / "dangling.npz"
    os.symlink(tmp_path / "nowhere" / "x.npz", dangling)
    for path, match in [(tmp_path / "dir", "is a directory"), (fifo, "is a FIFO"),
                        (link, "is a symbolic link"), (dangling, "is a symbolic link"),
                        (str(tmp_path / "dir") + "/", "names a directory"),
                        (tmp_path / "nowhere" / "x.npz", "no such file"),
                        (target / "x.npz", "not a directory"), ("/", "names a directory")]:
        with pytest.raises(StateFileError, match=match) as exc:
            shoot.save(path)
        assert str(exc.value).count(os.fsdecode(path)) == 1
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode) and os.path.islink(link)
    assert target.read_bytes() == b"mine" and (tmp_path / "dir").is_dir()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dangling.npz", "dir", "link.npz",
                                                         "target.npz", "x.fifo"]
    assert not [n for n in os.listdir("/") if ".tmp-" in n]


def test_save_never_replaces_a_device_node(tmp_path, saved):
    device = tmp_path / "null"
    try:
        os.mknod(device, 0o666 | stat.S_IFCHR, os.makedev(1, 3))  # what /dev/null is
    except (PermissionError, OSError):
        pytest.skip("mknod needs CAP_MKNOD")
    with pytest.raises(StateFileError, match="is a character device"):
        Shoot.load(saved[0]).save(device)
    assert stat.S_ISCHR(os.lstat(device).st_mode)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["null"]


def test_save_replaces_a_regular_file_atomically_keeping_its_mode(tmp_path, saved):
    shoot = Shoot.load(saved[0])
    path = tmp_path / "s.npz"
    path.write_bytes(b"old")
    os.chmod(path, 0o640)
    shoot.save(path)
    assert stat.S_IMODE(os.stat(path).st_mode) == 0o640
    assert Shoot.load(path).t == shoot.t
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.npz"]


@pytest.mark.parametrize("where", ["savez", "fsync", "replace", "interrupt"])
def test_a_failing_save_leaves_the_old_file_and_no_temporary(tmp_path, saved, monkeypatch, where):
    shoot = Shoot.load(saved[0])
    path = tmp_path / "s.npz"
    path.write_bytes(b"old")

    def fail(*args, **kwargs):
        raise KeyboardInterrupt if where == "interrupt" else OSError(28, "No space left on device")

    target = {"savez": (np, "savez"), "interrupt": (np, "savez"), "fsync": (os, "fsync"),
              "replace": (os, "replace")}[where]
    monkeypatch.setattr(*target, fail)
    with pytest.raises(KeyboardInterrupt if where == "interrupt" else StateFileError) as exc:
        shoot.save(path)
    monkeypatch.undo()
    if where != "interrupt":
        assert "no space left on device" in str(exc.value) and str(path) in str(exc.value)
    assert path.read_bytes() == b"old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.npz"]


def test_save_removes_stale_temporaries_of_dead_processes_only(tmp_path, saved):
    shoot = Shoot.load(saved[0])
    path = tmp_path / "state.npz"
    (tmp_path / f"state.npz.tmp-{2**22 + 12345}").write_bytes(b"half")  # no such pid
    (tmp_path / f"state.npz.tmp-{os.getppid()}").write_bytes(b"alive")  # a live process's
    state_file.save_atomically(shoot, path)
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "state.npz", f"state.npz.tmp-{os.getppid()}"]


def test_save_then_load_round_trips_every_member(tmp_path, saved):
    shoot = Shoot.load(saved[0])
    shoot.save(tmp_path / "again.npz")
    again = members_of(tmp_path / "again.npz")
    assert again.keys() == saved[1].keys()
    for key, value in saved[1].items():
        assert again[key].dtype == value.dtype and again[key].tobytes() == value.tobytes(), key


def test_a_zip64_end_record_cannot_smuggle_a_huge_directory(tmp_path, saved):
    raw = saved[0].read_bytes()
    at = raw.rfind(b"PK\x05\x06")
    locator = b"PK\x06\x07" + bytes(16)  # a zip64 locator before the end record
    (tmp_path / "z64.npz").write_bytes(raw[:at] + locator + raw[at:])
    refused(tmp_path / "z64.npz", "zip64")


def test_a_huge_npy_header_is_refused_without_numpys_unsafe_advice(tmp_path, saved):
    header = b"{'descr': '<f8', 'fortran_order': False, 'shape': (3,), " + b" " * 20000 + b"}\n"
    raw = b"\x93NUMPY\x02\x00" + len(header).to_bytes(4, "little") + header + bytes(24)
    message = refused(write_zip(tmp_path / "long.npz", {**saved[1], "light": raw}),
                      "header is longer than any array header")
    assert "allow_pickle" not in message and "trust" not in message
