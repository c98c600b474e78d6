# SPDX-License-Identifier: GPL-3.0-or-later
"""Fixtures shared by the core tests."""
import sys
from pathlib import Path

import pytest

from machinedancing.core.model import gp

# The builders beside this file (vmd_builders, bvh_builders, choreography) are imported by
# name from the tests in the stage folders below.
sys.path.insert(0, str(Path(__file__).resolve().parent))


@pytest.fixture
def one_blas_thread():
    """Small matrices: one BLAS thread (much faster when other work shares the 2 cores)."""
    with gp.single_threaded_blas():
        yield
