# SPDX-License-Identifier: GPL-3.0-or-later
"""Fixtures shared by the core tests."""
import pytest

from machinedancing.core import gp


@pytest.fixture
def one_blas_thread():
    """Small matrices: one BLAS thread (much faster when other work shares the 2 cores)."""
    with gp.single_threaded_blas():
        yield
