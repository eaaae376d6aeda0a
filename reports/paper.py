"""The paper's reported rows (reports/paper.json) as DataFrames, kept apart from measured rows.

Every row carries the label "reported in the paper" in its Source column; `markdown` prints these
tables in their own block under that label, never inside a table of measured runs.
"""
from __future__ import annotations

import json
from functools import lru_cache
from importlib import resources

import pandas as pd

from rctad.reports.cells import tick


@lru_cache(maxsize=1)
def paper_data() -> dict:
    """The parsed package data file paper.json."""
    return json.loads(resources.files("rctad.reports").joinpath("paper.json").read_text(encoding="utf-8"))


def paper_label() -> str:
    return paper_data()["label"]


def paper_table(table_id: str) -> pd.DataFrame | None:
    """Rows of the paper's table `table_id` ("I".."X"): Source, Method, Backbone, then the table's columns."""
    table = paper_data()["tables"].get(table_id)
    if table is None:
        return None
    rows = []
    for row in table["rows"]:
        values = {k: (tick(v) if isinstance(v, bool) else v) for k, v in row["values"].items()}
        rows.append({"Source": paper_label(), "Method": row["method"], "Backbone": row["backbone"], **values})
    df = pd.DataFrame(rows, columns=["Source", "Method", "Backbone", *table["columns"]]).astype(object)
    df = df.where(pd.notna(df), None)
    df.attrs.update(caption=table["caption"], source=paper_data()["source"])
    return df
