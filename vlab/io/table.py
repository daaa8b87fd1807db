"""A light table: named numpy columns of equal length.

What a run produces and writes (traces, the acquisition, the contact record) is a
:class:`Table`, so that ``vlab run`` never imports pandas (half a second of every start-up);
:meth:`Table.to_pandas` hands a table to analysis code, and :func:`as_table` takes a
:class:`pandas.DataFrame` back.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from typing import Any

import numpy as np


class Table(Mapping[str, np.ndarray]):
    """Columns by name, in order; every column a 1-D numpy array of the same length."""

    def __init__(self, columns: Mapping[str, Any], attrs: dict | None = None):
        self._cols: dict[str, np.ndarray] = {}
        n = None
        for name, values in columns.items():
            a = np.asarray(values)
            if a.ndim == 0:
                a = a.reshape(1)
            if a.ndim != 1:
                raise ValueError(f"Table: column {name!r} is not one-dimensional (shape {a.shape})")
            if n is not None and a.size != n:
                raise ValueError(f"Table: column {name!r} has {a.size} rows, the others {n}")
            n = a.size
            self._cols[str(name)] = a
        self.n_rows = 0 if n is None else n
        self.attrs = dict(attrs or {})

    # Mapping protocol
    def __getitem__(self, name: str) -> np.ndarray:
        return self._cols[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._cols)

    def __len__(self) -> int:
        return len(self._cols)

    @property
    def columns(self) -> list[str]:
        return list(self._cols)

    def select(self, names: list[str]) -> Table:
        return Table({n: self._cols[n] for n in names}, self.attrs)

    def rows_where(self, mask: np.ndarray) -> Table:
        return Table({n: c[mask] for n, c in self._cols.items()}, self.attrs)

    def to_pandas(self):
        """The table as a :class:`pandas.DataFrame` (imports pandas)."""
        import pandas as pd

        df = pd.DataFrame(dict(self._cols))
        df.attrs.update(self.attrs)
        return df

    def check_finite(self, what: str) -> None:
        """Refuse NaN or infinite numbers (a result file never carries them)."""
        bad = [n for n, c in self._cols.items() if c.dtype.kind in "fc" and not np.all(np.isfinite(c))]
        if bad:
            raise ValueError(f"{what}: non-finite values in column(s) {bad}; nothing written")

    def to_csv_text(self) -> str:
        """CSV with 10 significant digits for floats (beyond any solver or instrument accuracy),
        integers as integers, no "-0"; a table whose ``attrs`` carry a ``notice`` (the virtual
        acquisition's: synthetic) says it on a first line ``# <notice>`` (read back with
        ``pandas.read_csv(path, comment="#")``)."""
        cols = []
        for c in self._cols.values():
            if c.dtype.kind == "f":
                cols.append([f"{v:.10g}" for v in (c + 0.0).tolist()])
            elif c.dtype.kind == "b":
                cols.append(["True" if v else "False" for v in c.tolist()])
            else:
                cols.append([_field(v) for v in c.tolist()])
        notice = self.attrs.get("notice")
        lines = [f"# {notice}"] if notice else []
        lines.append(",".join(_field(n) for n in self._cols))
        lines += [",".join(row) for row in zip(*cols)]
        return "\n".join(lines) + "\n"


def _field(v: Any) -> str:
    s = str(v)
    return f'"{s.replace(chr(34), chr(34) * 2)}"' if any(ch in s for ch in ',"\n') else s


def as_table(data: Any) -> Table:
    """A :class:`Table` from a Table, a mapping of columns or a pandas DataFrame."""
    if isinstance(data, Table):
        return data
    if hasattr(data, "to_dict") and hasattr(data, "columns"):  # a DataFrame
        return Table({str(c): data[c].to_numpy() for c in data.columns}, dict(getattr(data, "attrs", {})))
    return Table(data)
