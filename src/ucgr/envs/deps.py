"""Installed versions of the packages a task family builds on, against the ranges ucgr supports.

The supported ranges are ucgr's own requirements (``pyproject.toml``, read back from the installed
package's metadata), so there is one list to keep. A task whose stack is out of range, or that fails
to build with the installed pair, is a one-line ``ConfigError`` naming both, before any compilation.
"""

from __future__ import annotations

from importlib import metadata

from ucgr.errors import ConfigError

# The packages whose releases have broken a task family (mujoco 4.1 broke Brax 0.14's model builder).
FAMILY_PACKAGES = {
    "antmaze": ("brax", "mujoco", "mujoco-mjx"),
    "navix": ("navix",),
}


def _norm(name: str) -> str:
    return name.lower().replace("_", "-")


def supported() -> dict[str, str]:
    """Package name -> version specifier, from ucgr's installed requirements (extras left out);
    empty when ucgr runs from a source tree it was not installed from."""
    from packaging.requirements import Requirement

    try:
        reqs = metadata.requires("ucgr") or []
    except metadata.PackageNotFoundError:
        return {}
    out = {}
    for line in reqs:
        r = Requirement(line)
        if r.marker is None:  # extras (cuda, test) carry an `extra == ...` marker
            out[_norm(r.name)] = str(r.specifier)
    return out


def installed(name: str) -> str | None:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return None


def describe(packages) -> str:
    """'brax 0.14.2 (supported ==0.14.2), mujoco 4.1.0 (supported <=4.0.1,>=4.0.1), ...'."""
    spec = supported()
    return ", ".join(f"{p} {installed(p) or 'not installed'} (supported {spec.get(_norm(p), 'any')})"
                     for p in packages)


def check_family(family: str) -> None:
    """Raise ConfigError if a package ``family``'s tasks need is missing or outside its supported range."""
    from packaging.specifiers import SpecifierSet
    from packaging.version import InvalidVersion, Version

    packages = FAMILY_PACKAGES.get(family, ())
    spec = supported()
    for p in packages:
        v = installed(p)
        s = spec.get(_norm(p))
        try:
            bad = v is None or (s is not None and Version(v) not in SpecifierSet(s))
        except InvalidVersion:
            bad = True
        if bad:
            raise ConfigError(f"{family} tasks need a supported {p}: installed {describe(packages)}; "
                              f"reinstall with the lock file: pip install -c requirements.lock -e .")


def broken_build(family: str, err: Exception) -> ConfigError:
    """The one-line error for a task that failed to build with the installed (in-range) packages."""
    return ConfigError(f"{family} task failed to build with the installed {describe(FAMILY_PACKAGES[family])}: "
                       f"{type(err).__name__}: {err}")

