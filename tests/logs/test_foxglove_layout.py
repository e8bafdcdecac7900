"""docs/foxglove_layout.json opens a flight log: every topic and message path it shows exists in
what the recorder writes (a layout naming a topic the log lacks shows an empty panel, silently)."""

import json
import re
from pathlib import Path

from logs.foxglove import SCHEMAS
from logs.topics import TOPICS

LAYOUT = Path(__file__).resolve().parents[2] / "docs" / "foxglove_layout.json"


def test_the_layout_shows_only_what_the_log_holds():
    layout = json.loads(LAYOUT.read_text())
    panels = layout["configById"]
    topics = set(TOPICS) | set(SCHEMAS)
    shown = set(panels["3D!flight"]["topics"]) | {panels["RosOut!log"]["topicToRender"]}
    paths = [p["value"] for k, v in panels.items() if k.startswith("Plot!") for p in v["paths"]]
    shown |= {re.match(r"(/[\w/]+)", p).group(1) for p in paths}
    assert shown <= topics, shown - topics
    assert {"/foxglove/scene", "/foxglove/pose", "/foxglove/log", "/state"} <= shown
    state_paths = [int(m.group(1)) for p in paths if (m := re.fullmatch(r"/state\.values\[(\d)\]", p))]
    from autopilot.vocabulary import QUAD_STATES

    labels = {p["value"]: p["label"] for v in panels.values() for p in v.get("paths", [])}
    for i in state_paths:  # each plotted state is labelled with its name in the state order
        assert labels[f"/state.values[{i}]"].startswith(QUAD_STATES[i]), (i, labels)

    def leaves(node):
        return [node] if isinstance(node, str) else leaves(node["first"]) + leaves(node["second"])

    assert sorted(leaves(layout["layout"])) == sorted(panels)  # every panel placed, none missing
