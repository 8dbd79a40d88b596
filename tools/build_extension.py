#!/usr/bin/env python3
"""Build the Blender extension zip: ``dist/markerless_mocap-<version>.zip``.

1. Downloads the wheels listed in ``blender_manifest.toml`` into ``./wheels`` (skipped when
   present), one ``pip download --only-binary=:all: --no-deps --platform <tag>
   --python-version 3.11 --implementation cp`` per package and platform tag
   (``PLATFORM_TAGS``; the manifest names the exact files, which are checked afterwards).
2. Runs Blender's own extension builder.  The ``bpy`` wheel ships Blender's scripts, among
   them ``bpy/<ver>/scripts/addons_core/bl_pkg/cli/blender_ext.py``, a stand-alone script
   (standard library only) implementing ``blender --command extension build / validate``:
   it runs with this Python, no Blender process needed.  Found without importing bpy; else
   ``--blender-ext PATH``; else a ``blender`` executable on PATH
   (``blender --command extension ...``).
3. Validates the zip (``validate``) and prints its size and file count.

Options: ``--split-platforms`` (one zip per platform, only its wheels), ``--no-wheels``
(build from a staged copy whose manifest drops ``wheels`` / ``platforms``: a zip for checking
the packaging offline, written as ``<id>-<version>-nowheels.zip``; it needs SciPy and
OpenCV installed in Blender's Python to run), ``--out-dir`` (default ``dist``).
Exit code 0 on success, 1 on failure (message on stderr).
"""
import argparse
import glob
import importlib.util
import os
import re
import shutil
import subprocess
import sys
import tempfile
import tomllib
import zipfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MANIFEST = "blender_manifest.toml"

# pip platform tags, one per Blender platform.  pip accepts older compatible wheels for a
# tag: manylinux_2_17 -> manylinux2014; macosx_13_0 -> SciPy's macosx_12_0_arm64 /
# macosx_10_13_x86_64 and OpenCV's macosx_13_0 wheels.
PLATFORM_TAGS = {
    "linux-x64": "manylinux_2_17_x86_64",
    "windows-x64": "win_amd64",
    "macos-arm64": "macosx_13_0_arm64",
    "macos-x64": "macosx_13_0_x86_64",
}
PYTHON_VERSION = "3.11"

# Directories never worth copying when staging a --no-wheels build.
_STAGE_IGNORE = (".git", ".venv", "out", "dist", "build", "cache", "wheels", "__pycache__",
                 ".pytest_cache", "bench", "tests", "docs")


class BuildError(Exception):
    pass


def read_manifest(root=ROOT):
    path = os.path.join(root, MANIFEST)
    with open(path, "rb") as f:
        return tomllib.load(f)


def _wheel_project(filename):
    """``scipy-1.15.3-cp311-...whl`` -> ``("scipy", "1.15.3")`` (normalised name)."""
    parts = os.path.basename(filename).split("-")
    return parts[0].lower().replace("_", "-"), parts[1]


def _wheel_platform(filename):
    tag = os.path.basename(filename)[:-len(".whl")].split("-")[-1]
    if "win_amd64" in tag:
        return "windows-x64"
    if "x86_64" in tag and "linux" in tag:
        return "linux-x64"
    if tag.startswith("macosx") and tag.endswith("arm64"):
        return "macos-arm64"
    if tag.startswith("macosx") and tag.endswith("x86_64"):
        return "macos-x64"
    return None


def download_wheels(manifest, root=ROOT, python=sys.executable, log=print):
    """Download every wheel the manifest lists that is not in ``./wheels`` yet."""
    wheels = manifest.get("wheels", [])
    missing = [w for w in wheels if not os.path.isfile(os.path.join(root, w))]
    if not missing:
        log("wheels: all {} present".format(len(wheels)))
        return
    dest = os.path.join(root, "wheels")
    os.makedirs(dest, exist_ok=True)
    jobs = []
    for w in missing:
        project, version = _wheel_project(w)
        platform = _wheel_platform(w)
        if platform not in PLATFORM_TAGS:
            raise BuildError(f"{MANIFEST}: cannot tell the platform of wheel {w!r}")
        jobs.append((project, version, PLATFORM_TAGS[platform]))
    for project, version, tag in sorted(set(jobs)):
        cmd = [python, "-m", "pip", "download", "--quiet", "--only-binary=:all:", "--no-deps",
               "--platform", tag, "--python-version", PYTHON_VERSION, "--implementation", "cp",
               "--dest", dest, f"{project}=={version}"]
        log("wheels: {}=={} for {}".format(project, version, tag))
        r = subprocess.run(cmd)
        if r.returncode != 0:
            raise BuildError(f"pip download failed for {project}=={version} ({tag})")
    still = [w for w in wheels if not os.path.isfile(os.path.join(root, w))]
    if still:
        got = sorted(os.listdir(dest))
        raise BuildError("wheels listed in {} but not downloaded (file names differ?): {}; "
                         "./wheels holds {}".format(MANIFEST, still, got))


def find_blender_ext():
    """Path of Blender's ``blender_ext.py`` inside the installed ``bpy`` package, or None."""
    spec = importlib.util.find_spec("bpy")
    dirs = []
    if spec is not None:
        if spec.submodule_search_locations:
            dirs.extend(spec.submodule_search_locations)
        elif spec.origin:
            dirs.append(os.path.dirname(spec.origin))
    for d in dirs:
        hits = sorted(glob.glob(os.path.join(d, "*", "scripts", "addons_core", "bl_pkg", "cli",
                                             "blender_ext.py")))
        if hits:
            return hits[-1]
    return None


def builder_command(blender_ext=None, python=sys.executable):
    """The command prefix running Blender's extension CLI (``[..., "build"|"validate"]``)."""
    path = blender_ext or find_blender_ext()
    if path:
        return [python, path]
    exe = shutil.which("blender")
    if exe:
        return [exe, "--factory-startup", "--command", "extension"]
    raise BuildError("Blender's extension builder not found: install the bpy wheel "
                     "(pip install bpy==4.5.4), pass --blender-ext PATH/TO/blender_ext.py "
                     "or put `blender` on PATH")


def strip_wheels(manifest_text):
    """Manifest text without the ``wheels = [...]`` and ``platforms = [...]`` arrays."""
    out = re.sub(r"(?ms)^wheels\s*=\s*\[.*?^\]\s*$\n?", "", manifest_text)
    out = re.sub(r"(?m)^platforms\s*=\s*\[[^\]]*\]\s*$\n?", "", out)
    return out


def stage_without_wheels(root, stage):
    """Copy the add-on sources to ``stage`` with a manifest that bundles no wheel."""
    def ignore(_d, names):
        return [n for n in names if n in _STAGE_IGNORE or n.endswith((".pyc", ".zip"))]
    shutil.copytree(root, stage, ignore=ignore, dirs_exist_ok=True)
    with open(os.path.join(root, MANIFEST), encoding="utf-8") as f:
        text = strip_wheels(f.read())
    tomllib.loads(text)  # still valid TOML
    with open(os.path.join(stage, MANIFEST), "w", encoding="utf-8") as f:
        f.write(text)
    return stage


def _run(cmd, log=print):
    log("$ " + " ".join(cmd))
    r = subprocess.run(cmd, capture_output=True, text=True)
    out = (r.stdout + r.stderr).strip()
    if out:
        log(out)
    if r.returncode != 0:
        raise BuildError("command failed ({}): {}".format(r.returncode, " ".join(cmd)))
    return out


def build(out_dir=None, no_wheels=False, split_platforms=False, blender_ext=None,
          root=ROOT, log=print):
    """Build (and validate) the extension; returns the list of zip paths written."""
    out_dir = os.path.abspath(out_dir or os.path.join(root, "dist"))
    os.makedirs(out_dir, exist_ok=True)
    manifest = read_manifest(root)
    base = "{}-{}".format(manifest["id"], manifest["version"])
    cmd = builder_command(blender_ext)
    with tempfile.TemporaryDirectory(prefix="mocap_ext_") as tmp:
        if no_wheels:
            if split_platforms:
                raise BuildError("--split-platforms needs the wheels (drop --no-wheels)")
            source = stage_without_wheels(root, os.path.join(tmp, "src"))
            target = os.path.join(out_dir, base + "-nowheels.zip")
            build_args = ["--output-filepath", target]
        else:
            download_wheels(manifest, root, log=log)
            source = root
            build_args = ["--output-dir", out_dir]
            if split_platforms:
                build_args.append("--split-platforms")
        before = set(glob.glob(os.path.join(out_dir, base + "*.zip")))
        stamp = {p: os.path.getmtime(p) for p in before}
        _run(cmd + ["build", "--source-dir", source] + build_args, log=log)
    zips = sorted(p for p in glob.glob(os.path.join(out_dir, base + "*.zip"))
                  if p not in stamp or os.path.getmtime(p) != stamp[p])
    if no_wheels:
        zips = [p for p in zips if p.endswith("-nowheels.zip")]
    else:
        zips = [p for p in zips if not p.endswith("-nowheels.zip")]
    if not zips:
        raise BuildError(f"the builder wrote no {base}*.zip in {out_dir}")
    for z in zips:
        _run(cmd + ["validate", z], log=log)
        with zipfile.ZipFile(z) as zf:
            n = len(zf.namelist())
        log("built {} ({:.1f} MB, {} files)".format(z, os.path.getsize(z) / 1e6, n))
    return zips


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out-dir", default=os.path.join(ROOT, "dist"))
    p.add_argument("--no-wheels", action="store_true",
                   help="build without bundling (or downloading) the wheels")
    p.add_argument("--split-platforms", action="store_true",
                   help="one zip per platform, holding only that platform's wheels")
    p.add_argument("--blender-ext", default=None, help="path to Blender's blender_ext.py")
    p.add_argument("--download-only", action="store_true", help="only fetch the wheels")
    args = p.parse_args(argv)
    try:
        if args.download_only:
            download_wheels(read_manifest())
            return 0
        build(args.out_dir, no_wheels=args.no_wheels, split_platforms=args.split_platforms,
              blender_ext=args.blender_ext)
    except BuildError as ex:
        print("error: {}".format(ex), file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
