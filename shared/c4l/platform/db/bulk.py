"""Bulk row helpers that work the same on SQLite and Postgres: chunked inserts, upserts and `IN` lookups."""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Sequence
from typing import Any, TypeVar

import numpy as np
from sqlalchemy import Row, Select, insert
from sqlalchemy.dialects import postgresql, sqlite
from sqlalchemy.orm import InstrumentedAttribute, Session

T = TypeVar("T")
# well below SQLite's 32,766 bound parameters per statement
CHUNK = 500


def chunks(items: Sequence[T], size: int = CHUNK) -> Iterator[Sequence[T]]:
    """Consecutive slices of at most `size` items."""
    for start in range(0, len(items), size):
        yield items[start : start + size]


def scalars_in(session: Session, query: Select[Any], column: InstrumentedAttribute[Any], values: Iterable[Any],
               size: int = CHUNK) -> list[Any]:
    """`query` narrowed to `column IN values`, one statement per chunk of distinct values, scalars concatenated.

    A single `IN` over a whole split passes SQLite's bound-parameter limit; order holds only inside a chunk.
    """
    out: list[Any] = []
    for part in chunks(list(dict.fromkeys(values)), size):
        out.extend(session.scalars(query.where(column.in_(part))))
    return out


def rows_in(session: Session, query: Select[Any], column: InstrumentedAttribute[Any], values: Iterable[Any],
            size: int = CHUNK) -> list[Row[Any]]:
    """`scalars_in` for queries of several columns: the rows of every chunk."""
    out: list[Row[Any]] = []
    for part in chunks(list(dict.fromkeys(values)), size):
        out.extend(session.execute(query.where(column.in_(part))).all())
    return out


def _dialect_insert(session: Session, model: type) -> Any:
    # on the Table, not the mapped class: Core executemany skips the ORM's per-row bulk bookkeeping
    table = model.__table__  # type: ignore[attr-defined]
    name = session.get_bind().dialect.name
    if name == "postgresql":
        return postgresql.insert(table)
    if name == "sqlite":
        return sqlite.insert(table)
    raise NotImplementedError(f"no upsert for database dialect {name!r}")


def insert_missing(session: Session, model: type, rows: Sequence[dict[str, Any]], *, key: str) -> set[Any]:
    """Insert rows whose unique `key` is not stored yet (concurrent inserts are safe); return the new keys."""
    new: set[Any] = set()
    column = model.__table__.c[key]  # type: ignore[attr-defined]
    for part in chunks(rows):
        stmt = _dialect_insert(session, model).on_conflict_do_nothing(index_elements=[column]).returning(column)
        new.update(session.connection().execute(stmt, list(part)).scalars().all())
    return new


def upsert(session: Session, model: type, rows: Sequence[dict[str, Any]], *, keys: Sequence[str],
           update: Sequence[str]) -> None:
    """Insert rows, or on a unique-key clash overwrite the `update` columns."""
    columns = model.__table__.c  # type: ignore[attr-defined]
    stmt = _dialect_insert(session, model)
    stmt = stmt.on_conflict_do_update(index_elements=[columns[k] for k in keys],
                                      set_={c: getattr(stmt.excluded, c) for c in update})
    for part in chunks(rows, 5000):
        session.connection().execute(stmt, list(part))


def insert_all(session: Session, model: type, rows: Sequence[dict[str, Any]]) -> None:
    """Plain bulk insert of many rows."""
    for part in chunks(rows, 5000):
        session.connection().execute(insert(model.__table__), list(part))  # type: ignore[attr-defined]


def insert_ignore(session: Session, model: type, rows: Sequence[dict[str, Any]], *, keys: Sequence[str]) -> None:
    """Insert rows, skipping those whose unique `keys` are already stored (a rerun of a job writes nothing twice)."""
    columns = model.__table__.c  # type: ignore[attr-defined]
    stmt = _dialect_insert(session, model).on_conflict_do_nothing(index_elements=[columns[k] for k in keys])
    for part in chunks(rows, 5000):
        session.connection().execute(stmt, list(part))


def _mark(session: Session) -> str:
    return "?" if session.get_bind().dialect.paramstyle == "qmark" else "%s"


def select_values(session: Session, sql: str, params: tuple[Any, ...]) -> list[tuple[Any, ...]]:
    """Rows of a plain SELECT through the driver (`?` marks become the driver's), skipping result processing."""
    return [tuple(row) for row in session.connection().exec_driver_sql(sql.replace("?", _mark(session)), params)]


def upsert_values(session: Session, model: type, columns: Sequence[str], values: Sequence[tuple[Any, ...]], *,
                  keys: Sequence[str], update: Sequence[str]) -> None:
    """`upsert` for plain values straight through the driver's executemany (about 4x faster on 100k rows).

    Values must already be in the driver's form: use `bind_value` for types SQLAlchemy converts (datetimes).
    """
    table = model.__table__  # type: ignore[attr-defined]
    connection = session.connection()
    mark = _mark(session)
    sql = (f"INSERT INTO {table.name} ({', '.join(columns)}) VALUES ({', '.join([mark] * len(columns))}) "
           f"ON CONFLICT ({', '.join(keys)}) DO UPDATE SET {', '.join(f'{c} = excluded.{c}' for c in update)}")
    for part in chunks(values, 5000):
        connection.exec_driver_sql(sql, list(part))


def bind_value(session: Session, model: type, column: str, value: Any) -> Any:
    """`value` as SQLAlchemy would hand it to this database's driver for `column`."""
    dialect = session.get_bind().dialect
    column_type = model.__table__.c[column].type  # type: ignore[attr-defined]
    processor = column_type.dialect_impl(dialect).bind_processor(dialect)
    return processor(value) if processor else value


def copy_values(session: Session, model: type, columns: Sequence[str], values: Iterable[tuple[Any, ...]]) -> None:
    """Plain insert of many rows of driver-form values: Postgres COPY, SQLite one executemany.

    Postgres takes 100k rows by COPY about 10x faster than by executemany (bench/bench_vlm.py's re-score).
    """
    table = model.__table__  # type: ignore[attr-defined]
    connection = session.connection()
    if connection.dialect.name == "postgresql":
        driver = connection.connection.driver_connection
        with driver.cursor() as cursor, cursor.copy(f"COPY {table.name} ({', '.join(columns)}) FROM STDIN") as copy:
            for row in values:
                copy.write_row(row)
        return
    sql = f"INSERT INTO {table.name} ({', '.join(columns)}) VALUES ({', '.join(['?'] * len(columns))})"
    connection.exec_driver_sql(sql, list(values))


# Postgres binary COPY: the big-endian field of each column type `copy_columns` takes, by its compiled name
_BINARY_FIELD = {"SMALLINT": ">i2", "INTEGER": ">i4", "BIGINT": ">i8", "REAL": ">f4", "DOUBLE PRECISION": ">f8"}
_BINARY_HEADER = b"PGCOPY\n\xff\r\n\x00" + bytes(8)  # signature, flags 0, no header extension
_BINARY_TRAILER = b"\xff\xff"


def copy_columns(session: Session, model: type, columns: Sequence[str], arrays: Sequence[np.ndarray]) -> None:
    """Plain insert of equal-length numeric arrays, one per column: Postgres binary COPY, SQLite one executemany.

    The binary stream is one numpy record array (per row: field count, then a length and a big-endian value per
    column), so a 100k-row write spends no Python per row (a 100k re-score's write: 0.3-0.6 s here, against
    0.4-0.6 s by text COPY fed row by row). Every value must be non-null, integers must fit their column, and
    the columns must be of a type in `_BINARY_FIELD`.
    """
    table = model.__table__  # type: ignore[attr-defined]
    connection = session.connection()
    if len(columns) != len(arrays) or len({len(a) for a in arrays}) > 1:
        raise ValueError("copy_columns needs one array per column, all of the same length")
    if connection.dialect.name != "postgresql":
        copy_values(session, model, columns, zip(*(np.asarray(a).tolist() for a in arrays), strict=True))
        return
    fields: list[tuple[str, str]] = [("n_fields", ">i2")]
    for name in columns:
        type_name = table.c[name].type.compile(dialect=connection.dialect)
        if type_name not in _BINARY_FIELD:
            raise TypeError(f"copy_columns cannot write {table.name}.{name} ({type_name}) in binary")
        fields += [(f"{name}.length", ">i4"), (name, _BINARY_FIELD[type_name])]
    records = np.empty(len(arrays[0]) if arrays else 0, dtype=fields)
    records["n_fields"] = len(columns)
    for name, values in zip(columns, arrays, strict=True):
        field = records.dtype[name]
        if field.kind == "i" and len(values) and not (
                np.iinfo(field).min <= np.min(values) and np.max(values) <= np.iinfo(field).max):
            raise ValueError(f"{table.name}.{name} holds values outside its {field.itemsize * 8}-bit integer range")
        records[f"{name}.length"] = field.itemsize
        records[name] = values
    driver = connection.connection.driver_connection
    sql = f"COPY {table.name} ({', '.join(columns)}) FROM STDIN (FORMAT BINARY)"
    with driver.cursor() as cursor, cursor.copy(sql) as copy:
        copy.write(_BINARY_HEADER + records.tobytes() + _BINARY_TRAILER)
