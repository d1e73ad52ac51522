"""msk.io.session: SessionWriter.write_rows writes what as many write calls write (rows, values, journal
flushes), across journal flushes and row groups."""

from __future__ import annotations

import numpy as np
import pyarrow.parquet as pq

from msk.io.parquet import read_journal
from msk.io.session import SessionWriter, read_session


def test_write_rows_is_write_row_by_row(tmp_path, anthrob):
    nq, m = anthrob.skeleton.nq, len(anthrob.muscles)
    rng = np.random.default_rng(1)
    n = 700                                       # over a row group (500) and several 0.5 s journal flushes
    t = np.arange(n) * 0.02
    q = rng.normal(size=(n, 4))
    alpha = np.concatenate([q / np.linalg.norm(q, axis=1)[:, None], rng.uniform(0.2, 1.5, (n, nq - 4))], 1)
    theta, force, current = rng.normal(size=(n, m)), 2.0 + rng.normal(size=(n, m)), rng.normal(size=(n, m))
    one, many = tmp_path / "one.parquet", tmp_path / "many.parquet"
    w1 = SessionWriter(one, anthrob, 50.0, 2.0, "sim", flush_every=0.5)
    w2 = SessionWriter(many, anthrob, 50.0, 2.0, "sim", flush_every=0.5)
    flushes1, flushes2 = [], []
    for k in range(n):
        w1.write(t[k], alpha[k], theta[k], force[k], current[k])
        flushes1.append(w1.rows_written)
    for k0 in range(0, n, 37):                   # blocks that do not line up with the flushes
        k1 = min(n, k0 + 37)
        w2.write_rows(t[k0:k1], alpha[k0:k1], theta[k0:k1], force[k0:k1], current[k0:k1])
        flushes2.append(w2.rows_written)
    assert flushes2 == flushes1[36::37] + ([flushes1[-1]] if n % 37 else [])
    # the same journal batches, row for row (a block's rows are copied in slices, not one by one)
    sizes = [[b.num_rows for b in read_journal(w.journal).table.to_batches()] for w in (w1, w2)]
    assert sizes[0] == sizes[1] and len(sizes[0]) >= 10
    w1.close()
    w2.close()
    a, b = pq.read_table(one), pq.read_table(many)
    assert a.to_pandas().equals(b.to_pandas()) and a.num_rows == n
    s = read_session(many, anthrob)
    np.testing.assert_array_equal(s.alpha, alpha)
    np.testing.assert_array_equal(s.force, force)
