"""Build the coopsearch image offline: ``python deploy/image/build.py [--base-image IMAGE]``.

1. The wheelhouse (``build/wheelhouse``): ``pip wheel`` of the project and everything it
   needs, on this host. Skipped when the tree's content hash (the packages' sources,
   ``pyproject.toml``, ``README.md``) is the one it was built from.
2. The image ``coopsearch:VERSION`` and ``coopsearch:latest`` from ``deploy/Dockerfile``, with
   the wheelhouse as its only input (``--no-index``). Skipped when ``coopsearch:VERSION``
   already carries this hash and base.

``make image`` runs this; ``make image BASE_IMAGE=coopsearch-base:bookworm`` builds on the
Debian base that ``make base-image`` makes.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("planners", "scenario", "netsim", "agent", "coordinator")
SUFFIXES = {".py", ".toml", ".csv", ".json5"}
WHEELHOUSE = ROOT / "build" / "wheelhouse"
CONTEXT = ROOT / "build" / "image"
#: Installed into the image beside the project: its init process (PID 1).
IMAGE_EXTRAS = ("dumb-init>=1.2",)


def source_hash() -> str:
    """SHA-256 over the files that go into the project's wheel, in a fixed order."""
    h = hashlib.sha256()
    files = [ROOT / "pyproject.toml", ROOT / "README.md"]
    for pkg in PACKAGES:
        files += sorted(p for p in (ROOT / pkg).rglob("*") if p.suffix in SUFFIXES and "__pycache__" not in p.parts)
    for path in files:
        h.update(str(path.relative_to(ROOT)).encode() + b"\0" + path.read_bytes() + b"\0")
    return h.hexdigest()[:16]


def project_version() -> str:
    with open(ROOT / "pyproject.toml", "rb") as fh:
        return str(tomllib.load(fh)["project"]["version"])


def wire_version() -> str:
    sys.path.insert(0, str(ROOT))
    from netsim.messages import WIRE_VERSION

    return str(WIRE_VERSION)


def build_wheelhouse(digest: str) -> bool:
    """(Re)build the wheelhouse unless it was built from ``digest``; True if it was rebuilt."""
    stamp = WHEELHOUSE / ".source-hash"
    if stamp.exists() and stamp.read_text().strip() == digest:
        print(f"wheelhouse: up to date ({digest})")
        return False
    shutil.rmtree(WHEELHOUSE, ignore_errors=True)
    WHEELHOUSE.mkdir(parents=True)
    subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--wheel-dir", str(WHEELHOUSE), str(ROOT),
                    *IMAGE_EXTRAS], check=True)
    stamp.write_text(digest + "\n")
    print(f"wheelhouse: {len(list(WHEELHOUSE.glob('*.whl')))} wheels ({digest})")
    return True


def image_labels(tag: str) -> dict[str, str] | None:
    out = subprocess.run(["docker", "image", "inspect", "--format", "{{json .Config.Labels}}", tag],
                         capture_output=True, text=True)
    if out.returncode != 0:
        return None
    return json.loads(out.stdout or "null") or {}


def build_image(digest: str, base: str, repo: str) -> None:
    version, wire = project_version(), wire_version()
    tag = f"{repo}:{version}"
    labels = image_labels(tag)
    if labels and labels.get("org.coopsearch.source") == digest and labels.get("org.coopsearch.base") == base:
        print(f"image: {tag} up to date ({digest})")
        subprocess.run(["docker", "tag", tag, f"{repo}:latest"], check=True)
        return
    shutil.rmtree(CONTEXT, ignore_errors=True)
    CONTEXT.mkdir(parents=True)
    shutil.copy(ROOT / "deploy" / "Dockerfile", CONTEXT / "Dockerfile")
    shutil.copytree(WHEELHOUSE, CONTEXT / "wheelhouse")
    env = {**os.environ, "DOCKER_BUILDKIT": "0"}  # the legacy builder: no buildx needed
    subprocess.run(["docker", "build", "-q", "--build-arg", f"BASE_IMAGE={base}", "--build-arg", f"VERSION={version}",
                    "--build-arg", f"WIRE_VERSION={wire}", "--build-arg", f"SOURCE_HASH={digest}",
                    "--label", f"org.coopsearch.base={base}", "-t", tag, "-t", f"{repo}:latest", str(CONTEXT)],
                   check=True, env=env, stdout=subprocess.DEVNULL)
    print(f"image: built {tag} and {repo}:latest on {base} ({digest})")


def main() -> int:
    p = argparse.ArgumentParser(prog="build.py", description=__doc__.splitlines()[0])
    p.add_argument("--base-image", default=os.environ.get("BASE_IMAGE") or "python:3.11-slim")
    p.add_argument("--repository", default="coopsearch")
    p.add_argument("--wheelhouse-only", action="store_true")
    args = p.parse_args()
    digest = source_hash()
    try:
        build_wheelhouse(digest)
        if not args.wheelhouse_only:
            build_image(digest, args.base_image, args.repository)
    except subprocess.CalledProcessError as exc:
        print(f"build.py: {' '.join(map(str, exc.cmd[:3]))} failed with exit status {exc.returncode}", file=sys.stderr)
        return 1
    except FileNotFoundError as exc:
        print(f"build.py: {exc.filename} is not installed", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
