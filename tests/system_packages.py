"""Debian packages that some tests need beside the Python dependencies
(libtbb12 for the ecos binary, valgrind), installed by the test set-up
where that is possible (CI runs as root with apt-get), and a loud skip
where it is not."""
import os
import shutil
import subprocess
import warnings

import pytest

from limits import HANG_TIMEOUT_S


def install_debian_package(package):
    """apt-get install ``package`` when this is root with apt-get (CI is);
    False otherwise."""
    if shutil.which("apt-get") is None or os.geteuid() != 0:
        return False
    env = {**os.environ, "DEBIAN_FRONTEND": "noninteractive"}
    for command in (["apt-get", "update", "-qq"], ["apt-get", "install", "-y", "-qq", package]):
        if subprocess.run(command, env=env, capture_output=True,
                          timeout=HANG_TIMEOUT_S).returncode != 0:
            return False
    return True


def skip_loudly(what, reason):
    """Skip with a warning in the summary, so a skipped check is seen."""
    warnings.warn(f"{what} skipped: {reason}")
    pytest.skip(reason)
