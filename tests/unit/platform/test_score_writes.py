"""Bulk score writes: binary COPY on Postgres and executemany on SQLite store exactly the rows they are given."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from sqlalchemy import select
from sqlalchemy.orm import Session, sessionmaker

from c4l.platform.db.base import utcnow
from c4l.platform.db.bulk import copy_columns
from c4l.platform.db.engine import make_engine, make_session_factory
from c4l.platform.db.migrate import upgrade
from c4l.platform.db.models import Image, ImageScore, Scenario, Vlm
from c4l.platform.scores import ensure_vlm_key, replace_scores
from tests.conftest import PG_URL, _answers, _reset_postgres

pytestmark = pytest.mark.unit


@pytest.fixture(params=["sqlite", "postgres"])
def sessions(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[sessionmaker[Session]]:
    if request.param == "postgres":
        if not _answers("127.0.0.1", 5432):
            pytest.skip("Postgres (127.0.0.1:5432) does not answer")
        _reset_postgres()
        url = PG_URL
    else:
        url = f"sqlite:///{tmp_path}/c4l.sqlite"
    engine = make_engine(url)
    upgrade(url, engine=engine)
    yield make_session_factory(engine)
    engine.dispose()


def _scenario(session: Session, name: str) -> int:
    scenario = Scenario(name=name, positive_prompts=["a road in fog"], neutral_prompts=["a clear day"], threshold=0.5)
    session.add(scenario)
    session.flush()
    return scenario.id


def _stored(session: Session, scenario_id: int, key: int) -> dict[int, float]:
    rows = session.execute(select(ImageScore.image_id, ImageScore.confidence)
                           .where(ImageScore.scenario_id == scenario_id, ImageScore.vlm_key == key))
    return dict(rows.tuples().all())


def test_replace_scores_stores_every_double_exactly_and_replaces_only_its_range(sessions) -> None:
    rng = np.random.default_rng(0)
    ids = np.arange(1, 2001) * 3  # not consecutive: the ids travel as given
    first, second = rng.random(len(ids)), rng.random(len(ids) // 2)
    with sessions.begin() as session:
        fog, glare = _scenario(session, "fog"), _scenario(session, "glare")
        key = ensure_vlm_key(session, "vlm-a")
        replace_scores(session, scenario_id=fog, vlm_key=key, image_ids=ids, confidences=first)
        replace_scores(session, scenario_id=glare, vlm_key=key, image_ids=ids, confidences=first)
        # a re-score of fog over a smaller pool: fog's rows are exactly the new ones, glare's stay
        replace_scores(session, scenario_id=fog, vlm_key=key, image_ids=ids[::2], confidences=second)
    with sessions() as session:
        assert _stored(session, fog, key) == dict(zip(ids[::2].tolist(), second.tolist(), strict=True))
        assert _stored(session, glare, key) == dict(zip(ids.tolist(), first.tolist(), strict=True))


def test_copy_columns_refuses_ragged_arrays_integers_out_of_range_and_text_columns(sessions) -> None:
    with sessions.begin() as session:
        with pytest.raises(ValueError, match="same length"):
            copy_columns(session, ImageScore, ("scenario_id", "vlm_key", "image_id", "confidence"),
                         [np.ones(3), np.ones(3), np.ones(2), np.ones(3)])
    with sessions.begin() as session:
        if session.get_bind().dialect.name == "postgresql":
            with pytest.raises(ValueError, match="image_id holds values outside its 32-bit"):
                copy_columns(session, ImageScore, ("scenario_id", "vlm_key", "image_id", "confidence"),
                             [np.ones(1, int), np.ones(1, int), np.asarray([2**31]), np.ones(1)])
    with sessions.begin() as session:
        if session.get_bind().dialect.name == "postgresql":
            with pytest.raises(TypeError, match="vlms.name"):
                copy_columns(session, Vlm, ("name", "created_at"), [np.asarray(["x"]), np.asarray([utcnow()])])
        else:  # SQLite takes any value through executemany
            copy_columns(session, Image, ("sha256", "width", "height", "format", "size_bytes", "source", "created_at"),
                         [np.asarray(["a" * 64]), np.asarray([4]), np.asarray([4]), np.asarray(["png"]),
                          np.asarray([10]), np.asarray(["x.png"]), np.asarray([utcnow().isoformat()])])
            assert session.scalar(select(Image.width)) == 4
