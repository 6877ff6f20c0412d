"""etc/rams.toml and docs/configuration.md are what the schema's own key descriptions say."""

import typing

from rams_daemon import config_doc
from rams_daemon.config import Config, load_config


def test_the_generated_files_are_current():
    assert config_doc.stale() == [], "run: python -m rams_daemon.config_doc --write"
    assert config_doc.main(["--check"]) == 0


def test_every_key_is_documented_with_its_choices():
    for table in config_doc.tables():
        if not table.documented:
            continue
        for group in config_doc.groups(table.keys):
            head = group[0]
            assert head.doc, f"[{table.path}] {head.name}: no doc"
            for k in group:
                if typing.get_origin(k.type) is typing.Literal and k.name != "name":
                    missing = [c for c in typing.get_args(k.type) if c not in head.doc]
                    assert missing == [], f"[{table.path}] {k.name}: the doc does not name {missing}"


def test_the_default_file_is_the_built_in_defaults_and_says_each_one(tmp_path):
    assert load_config(config_doc.TOML_FILE) == Config()
    text = config_doc.render_toml()
    assert "# Pressure-monitor sampling rate. Unit: Hz. Range [0.1, 1000]. Default 10.0.\nhz = 10.0\n" in text
    assert "Defaults 0.5 / 0.25 / 0.15 / 0.1.\nw_c = 0.5\nw_m = 0.25" in text  # a group shares one comment


def test_a_changed_description_makes_the_files_stale(monkeypatch):
    original = config_doc.render_toml()
    monkeypatch.setattr(config_doc, "TOML_HEAD", config_doc.TOML_HEAD + "\n# changed")
    assert config_doc.render_toml() != original
    assert config_doc.TOML_FILE in config_doc.stale()
