"""The API's CPU pool (app/services/cpu.py): large inputs are parsed in another, niced process; small
ones in the calling thread, so that they never wait behind a large one."""

from __future__ import annotations

import os

import numpy as np
import pytest

from app.services import cpu


def pid_and_nice(data) -> tuple[int, int, int]:
    return os.getpid(), os.nice(0), len(data)


def refuse(data) -> None:
    raise ValueError(f"refused {len(data)} bytes")


@pytest.fixture
def pool():
    cpu.configure(1, nice=3)
    yield
    cpu.configure(0)


def test_large_inputs_run_in_a_niced_process_small_ones_in_place(pool):
    here_nice = os.nice(0)
    small = cpu.run(pid_and_nice, b"x" * (cpu.INLINE_BYTES - 1))
    assert small == (os.getpid(), here_nice, cpu.INLINE_BYTES - 1)
    large = b"x" * (cpu.INLINE_BYTES + 1)
    pid, nice, n = cpu.run(pid_and_nice, large)
    assert pid != os.getpid() and nice == min(19, here_nice + 3) and n == len(large)
    big_file = b"y" * (3 << 20)  # over 1 MiB: sent through a temporary file, arrives whole
    assert cpu.run(pid_and_nice, big_file)[2] == 3 << 20
    array = np.zeros(cpu.INLINE_BYTES // 8 + 1)  # arrays count by their bytes
    assert cpu.run(pid_and_nice, array)[0] != os.getpid()


def test_exceptions_from_the_pool_propagate_as_raised(pool):
    with pytest.raises(ValueError, match=f"refused {cpu.INLINE_BYTES} bytes"):
        cpu.run(refuse, b"z" * cpu.INLINE_BYTES)
