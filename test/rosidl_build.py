"""Build a ROS message package (here tf2_msgs/TFMessage) with the rosidl generator wheels on
PyPI, the way ``rosidl_generate_interfaces`` would, for tests that need a message package that
has no wheel: ``.msg`` → ``.idl`` → type hash → C, Python, and the C, Fast DDS and
introspection type supports, compiled with the system C/C++ compiler against the headers and
libraries of the ``ros-jazzy-*`` wheels. Returns the directory to put on ``sys.path``."""

from __future__ import annotations

import hashlib
import os
import pathlib
import shutil
import subprocess
import sys
import sysconfig

#: tf2_msgs/msg/TFMessage.msg as ros2/geometry2 defines it.
TF_MESSAGE = "geometry_msgs/TransformStamped[] transforms\n"


def _run(argv, cwd):
    done = subprocess.run(argv, cwd=cwd, capture_output=True, text=True)
    if done.returncode:
        raise RuntimeError(f"{' '.join(argv[:3])} ...: {done.stderr[-2000:]}")


def build_tf2_msgs(root: pathlib.Path) -> pathlib.Path:
    """Build tf2_msgs into ``root`` (reused when already built from the same inputs)."""
    prefix = pathlib.Path(sys.prefix)
    stamp = hashlib.sha256((TF_MESSAGE + str(prefix) + sys.version).encode()).hexdigest()[:16]
    out = root / f"tf2_msgs-{stamp}"
    if (out / "ok").exists():
        return out / "python"
    if out.exists():
        shutil.rmtree(out)
    before = os.environ.get("AMENT_PREFIX_PATH")
    os.environ.setdefault("AMENT_PREFIX_PATH", str(prefix))  # the generators find templates so
    try:
        return _build(out, prefix, stamp)
    finally:  # other tests start processes with this environment
        if before is None:
            os.environ.pop("AMENT_PREFIX_PATH", None)
        else:
            os.environ["AMENT_PREFIX_PATH"] = before


def _build(out: pathlib.Path, prefix: pathlib.Path, stamp: str) -> pathlib.Path:
    from rosidl_adapter.msg import convert_msg_to_idl
    from rosidl_cli.command.hash.api import generate_type_hashes
    from rosidl_generator_c.cli import GenerateC
    from rosidl_generator_py.cli import GeneratePython
    from rosidl_typesupport_c.cli import GenerateCTypesupport
    from rosidl_typesupport_fastrtps_c.cli import GenerateFastRTPSCTypesupport
    from rosidl_typesupport_introspection_c.cli import GenerateIntrospectionCTypesupport

    src = out / "src"
    (src / "msg").mkdir(parents=True)
    (src / "msg" / "TFMessage.msg").write_text(TF_MESSAGE)
    convert_msg_to_idl(src, "tf2_msgs", pathlib.Path("msg/TFMessage.msg"), out / "idl" / "msg")
    files = [f"{out / 'idl'}:msg/TFMessage.idl"]
    share = [str(prefix / "share")]
    generate_type_hashes(package_name="tf2_msgs", interface_files=files, include_paths=share,
                         output_path=out / "hash")
    gen = out / "gen"
    for name, extension in [("c", GenerateC), ("py", GeneratePython),
                            ("typesupport_c", GenerateCTypesupport),
                            ("fastrtps_c", GenerateFastRTPSCTypesupport),
                            ("introspection_c", GenerateIntrospectionCTypesupport)]:
        extension(name).generate("tf2_msgs", files, share, gen / name)

    include = out / "include"
    (include / "tf2_msgs").mkdir(parents=True)
    for part in ("c", "fastrtps_c", "introspection_c"):
        shutil.copytree(gen / part, include / "tf2_msgs", dirs_exist_ok=True)
    lib = out / "lib"
    lib.mkdir()
    incs = [f"-I{include}", f"-I{prefix / 'include'}"] + [
        f"-I{p}" for p in sorted((prefix / "include").iterdir())] + [
        f"-I{sysconfig.get_paths()['include']}"]
    from numpy import get_include
    incs.append(f"-I{get_include()}")
    libs = [f"-L{prefix / 'lib'}", f"-L{lib}", f"-Wl,-rpath,{lib}",
            f"-Wl,-rpath,{prefix / 'lib'}"]

    def shared(name, sources, link, cxx=False):
        compiler = "g++" if cxx else "gcc"
        std = ["-std=c++17"] if cxx else []
        _run([compiler, "-shared", "-fPIC", "-O1", *std, *incs, *map(str, sources), *libs,
              *[f"-l{n}" for n in link], f"-Wl,-soname,{name.name}", "-o", str(name)], out)

    detail = gen / "c" / "msg" / "detail"
    shared(lib / "libtf2_msgs__rosidl_generator_c.so",
           [detail / "tf_message__description.c", detail / "tf_message__functions.c",
            detail / "tf_message__type_support.c"],
           ["geometry_msgs__rosidl_generator_c", "rosidl_runtime_c", "rcutils"])
    shared(lib / "libtf2_msgs__rosidl_typesupport_introspection_c.so",
           [gen / "introspection_c" / "msg" / "detail" / "tf_message__type_support.c"],
           ["tf2_msgs__rosidl_generator_c", "geometry_msgs__rosidl_typesupport_introspection_c",
            "geometry_msgs__rosidl_generator_c", "rosidl_runtime_c"])
    shared(lib / "libtf2_msgs__rosidl_typesupport_fastrtps_c.so",
           [gen / "fastrtps_c" / "msg" / "detail" / "tf_message__type_support_c.cpp"],
           ["tf2_msgs__rosidl_generator_c", "geometry_msgs__rosidl_typesupport_fastrtps_c",
            "geometry_msgs__rosidl_generator_c", "rosidl_typesupport_fastrtps_c",
            "rosidl_typesupport_fastrtps_cpp", "fastcdr", "rmw", "rosidl_runtime_c", "rcutils"],
           cxx=True)
    shared(lib / "libtf2_msgs__rosidl_typesupport_c.so",
           [gen / "typesupport_c" / "msg" / "tf_message__type_support.cpp"],
           ["rosidl_typesupport_c", "rosidl_runtime_c", "rcpputils", "rcutils"], cxx=True)
    python = out / "python"
    package = python / "tf2_msgs"
    shutil.copytree(gen / "py", package)
    (package / "__init__.py").write_text("")
    (package / "msg" / "__init__.py").write_text(
        "from tf2_msgs.msg._tf_message import TFMessage  # noqa: F401\n")
    shared(lib / "libtf2_msgs__rosidl_generator_py.so", [package / "msg" / "_tf_message_s.c"],
           ["tf2_msgs__rosidl_generator_c", "geometry_msgs__rosidl_generator_py",
            "geometry_msgs__rosidl_generator_c", "rosidl_runtime_c", "rcutils"])
    shared(package / "tf2_msgs_s__rosidl_typesupport_c.so",
           [package / "_tf2_msgs_s.ep.rosidl_typesupport_c.c"],
           ["tf2_msgs__rosidl_generator_py", "tf2_msgs__rosidl_typesupport_c",
            "tf2_msgs__rosidl_generator_c", "rosidl_runtime_c"])
    (out / "ok").write_text(stamp)
    return python


def load_tf2_msgs(python: pathlib.Path) -> None:
    """Make the built tf2_msgs importable and its type supports findable in this process:
    rosidl_typesupport_c opens them by file name, which the loader resolves to a library of
    that name already loaded (LD_LIBRARY_PATH is read only at process start)."""
    import ctypes

    lib = python.parent / "lib"
    for name in ("rosidl_generator_c", "rosidl_typesupport_fastrtps_c",
                 "rosidl_typesupport_introspection_c", "rosidl_typesupport_c"):
        ctypes.CDLL(str(lib / f"libtf2_msgs__{name}.so"), mode=ctypes.RTLD_GLOBAL)
    if str(python) not in sys.path:
        sys.path.insert(0, str(python))
