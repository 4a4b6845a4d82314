"""Reading the files a user brings (data tables, manifests, run.json) within size limits.

Every failure is a ``DataError`` naming the file, the column where there is one, and the limit.
Limits (per file): MAX_FILE_BYTES for a data file (text, CSV, Parquet segment), MAX_ROWS rows,
MAX_DOC_BYTES for a manifest or run.json. They are checked on the file's size and the Parquet
metadata before anything is loaded, so a multi-GB file is refused at once.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
from pzdrig.identify.errors import DataError

MAX_FILE_BYTES = 512 * 2**20  # a data file: about 8 million rows of 4 numbers as text
MAX_ROWS = 10_000_000  # rows of one file or one run (2.8 h at 1 kHz; 80 MB per float64 column)
MAX_DOC_BYTES = 16 * 2**20  # a manifest (TOML) or a run.json

TEXT_KINDS = ("text", "csv")


def exists(path: Path) -> bool:
    """Whether ``path`` exists; DataError for a path the OS cannot look up (name too long, no permission)."""
    try:
        return path.exists()
    except OSError as exc:
        raise DataError(str(path), None, f"cannot look up the file ({exc.strerror})") from None


def check_size(path: Path, limit: int) -> int:
    """The size of ``path`` in bytes; DataError when it is not a readable file or is above ``limit``."""
    try:
        size = path.stat().st_size
    except OSError as exc:
        raise DataError(str(path), None, f"cannot read the file ({exc.strerror})") from None
    if not path.is_file():
        raise DataError(str(path), None, "not a regular file")
    if size > limit:
        raise DataError(str(path), None, f"file is {size} bytes, above the limit of {limit} bytes")
    return size


def read_document(path: Path) -> str:
    """The UTF-8 text of a manifest or run.json (at most MAX_DOC_BYTES)."""
    check_size(path, MAX_DOC_BYTES)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise DataError(str(path), None, f"cannot read the file ({exc.strerror})") from None
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise DataError(str(path), None, f"not UTF-8 text (byte {exc.start} is 0x{raw[exc.start]:02x})") from None


def read_parquet(path: Path, columns: list[str], required: tuple[str, ...] | list[str] = (),
                 row_limit: int | None = None) -> pd.DataFrame:
    """The ``columns`` a Parquet file has (only those are loaded) as a DataFrame; DataError when one of
    ``required`` is missing, or the file is above MAX_FILE_BYTES or ``row_limit`` rows (default
    MAX_ROWS), judged on the file's size and footer before any column is read."""
    row_limit = MAX_ROWS if row_limit is None else row_limit
    check_size(path, MAX_FILE_BYTES)
    try:
        handle = pq.ParquetFile(path)
        rows = handle.metadata.num_rows
        names = list(handle.schema_arrow.names)
    except (pa.ArrowException, OSError, ValueError, TypeError, IndexError) as exc:
        # a truncated or corrupt file: pyarrow reports it as one of these
        raise DataError(str(path), None, f"not a readable Parquet file ({type(exc).__name__}: {exc})") from None
    if rows > row_limit:
        raise DataError(str(path), None, f"{rows} rows, above the limit of {row_limit} rows")
    for name in required:
        if name not in names:
            raise DataError(str(path), name, f"missing column (file has {names[:20]})")
    try:  # the pandas metadata (index, dtypes) is not needed, and a garbled one must not matter
        return handle.read(columns=[c for c in names if c in columns]).to_pandas(ignore_metadata=True)
    except (pa.ArrowException, OSError, ValueError, TypeError, IndexError, KeyError) as exc:
        raise DataError(str(path), None, f"not a readable Parquet file ({type(exc).__name__}: {exc})") from None


def _read_text(path: Path, kind: str, columns: list[str]) -> pd.DataFrame:
    check_size(path, MAX_FILE_BYTES)
    options = {"comment": "#", "nrows": MAX_ROWS + 1, "encoding": "utf-8-sig"}  # a BOM (Excel) is dropped
    try:
        if kind == "csv":
            frame = pd.read_csv(path, **options)
            if not set(columns) & {str(c) for c in frame.columns}:  # no header line
                frame = pd.read_csv(path, header=None, **options)
        else:
            frame = pd.read_csv(path, sep=r"\s+", header=None, **options)
    except pd.errors.EmptyDataError:
        raise DataError(str(path), None, "empty file: no data rows") from None
    except UnicodeDecodeError as exc:
        raise DataError(str(path), None, f"not UTF-8 text (byte {exc.start})") from None
    except (pd.errors.ParserError, ValueError, OSError) as exc:
        message = str(exc).strip().splitlines()[-1] if str(exc).strip() else type(exc).__name__
        raise DataError(str(path), None, f"not a readable {kind} table ({message})") from None
    if len(frame) > MAX_ROWS:
        raise DataError(str(path), None, f"more than {MAX_ROWS} rows (the limit)")
    return frame


def numeric_column(frame: pd.DataFrame, name: str, source: str, allow_nan: bool = False) -> np.ndarray:
    """Column ``name`` as finite float64; DataError naming the column for text, bool, complex,
    date values, NaN or inf (with the first bad row); ``allow_nan``: NaN/inf are kept (a sensor that
    was off for some samples)."""
    series = frame[name]
    if isinstance(series, pd.DataFrame):
        raise DataError(source, name, "the file has this column more than once")
    dtype = series.dtype
    if pd.api.types.is_bool_dtype(dtype) or pd.api.types.is_complex_dtype(dtype) or not (
            pd.api.types.is_numeric_dtype(dtype) or pd.api.types.is_object_dtype(dtype)
            or pd.api.types.is_string_dtype(dtype)):
        raise DataError(source, name, f"values are {dtype}, not real numbers")
    if pd.api.types.is_numeric_dtype(dtype):
        values = series.to_numpy(dtype=float, na_value=np.nan)
    else:
        values = pd.to_numeric(series, errors="coerce").to_numpy(dtype=float, na_value=np.nan)
        text = series.astype(str).str.strip().str.lower()
        bad = np.isnan(values) & ~series.isna().to_numpy() & ~text.isin(["nan", "na", "null", ""]).to_numpy()
        if bad.any():
            row = int(np.argmax(bad))
            raise DataError(source, name, f"{int(bad.sum())} non-numeric values (first at row {row}: "
                                          f"{str(series.iloc[row])[:40]!r})")
    if not allow_nan:
        check_finite(values, name, source)
    return values


def check_finite(values: np.ndarray, name: str, source: str) -> None:
    """DataError naming the column and the first row when ``values`` hold NaN or inf."""
    bad = ~np.isfinite(values)
    if bad.any():
        first = int(np.argmax(bad))
        raise DataError(source, name, f"{int(bad.sum())} NaN/inf values (first at row {first})")


def read_table(path: Path, kind: str, columns: list[str], wanted: list[str]) -> dict[str, np.ndarray]:
    """The ``wanted`` ones of ``columns`` of a data file (``kind`` text, csv or parquet) as finite float64.

    Text files without a header line (and CSV without one) are positional: the manifest's columns
    in order; a file with more columns keeps the first ones.
    """
    source = str(path)
    if not exists(path):
        raise DataError(source, None, "file not found")
    if kind == "parquet":
        frame = read_parquet(path, wanted, required=columns)
    else:
        frame = _read_text(path, kind, columns)
    frame.columns = [c if isinstance(c, int) else str(c) for c in frame.columns]
    if list(frame.columns) == list(range(frame.shape[1])):  # positional columns
        if frame.shape[1] < len(columns):
            missing = columns[frame.shape[1]]
            raise DataError(source, missing, f"missing column: the file has {frame.shape[1]} columns, "
                                             f"the manifest names {len(columns)}")
        frame = frame.iloc[:, : len(columns)]
        frame.columns = columns
    for name in columns:
        if name not in frame.columns:
            raise DataError(source, name, f"missing column (file has {list(frame.columns)[:20]})")
    return {name: numeric_column(frame, name, source) for name in wanted}
