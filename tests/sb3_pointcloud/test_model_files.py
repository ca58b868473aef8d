"""A model's env options: recorded with it, read from the zip's JSON alone (nothing unpickled)."""

import base64
import json
import os
import pickle
import zipfile

import pytest
from stable_baselines3.common.env_util import make_vec_env

from sb3_pointcloud import CollisionFreeWrapper, Rainbow
from sb3_pointcloud.model_files import model_env_options, saved_data
from search_coverage_envs.search_coverage import SearchCoverageEnv

PRETRAINED = os.path.join(os.path.dirname(__file__), "..", "..", "pretrained", "rainbow", "SearchCoverage-v0_1",
                          "SearchCoverage-v0.zip")
KW = {"sensor_resolution": (40, 24), "max_points": 192, "time_feature": True}


def _saved(tmp_path, name, **env_kw):
    env = make_vec_env(lambda: CollisionFreeWrapper(SearchCoverageEnv(**{**KW, **env_kw})))
    model = Rainbow("PointCloudPolicy", env, buffer_size=10,
                    policy_kwargs={"features_extractor_kwargs": {"arch": "Cs8h1", "k": 4}, "net_arch": [8]})
    path = str(tmp_path / f"{name}.zip")
    model.save(path)
    return path


def test_option_sets_of_one_channel_count_are_told_apart(tmp_path):
    a = _saved(tmp_path, "a", time_horizon=65)
    b = _saved(tmp_path, "b", time_horizon=100, trail_points=32)
    oa, ob = model_env_options(a), model_env_options(b)
    assert oa["time_horizon"] == 65 and ob["time_horizon"] == 100 and ob["trail_points"] == 32
    assert oa["time_feature"] and not oa["trail"] and oa["max_points"] == 192
    assert model_env_options(a, steps=40)["time_horizon"] == 40  # the protocol's length wins when given
    # and the env built from them gives the observation the model was trained on
    env = SearchCoverageEnv(**{"sensor_resolution": (40, 24), **ob})
    assert env.observation_space.shape == Rainbow.load(b, buffer_size=1).observation_space.shape


def _without_env_options(path, out):
    """The zip as SB3 models saved before a114abf were: the same, less the ``env_options`` entry."""
    with zipfile.ZipFile(path) as src, zipfile.ZipFile(out, "w") as dst:
        for item in src.infolist():
            content = src.read(item)
            if item.filename == "data":
                data = json.loads(content)
                del data["env_options"]
                content = json.dumps(data)
            dst.writestr(item, content)
    return out


def test_a_zip_saved_before_options_were_recorded_decodes_them_from_the_shape(tmp_path):
    # The shipped agent was such a zip until it was re-shipped with its options recorded, so
    # the old form is rebuilt here from a fresh save.
    new = _saved(tmp_path, "new", trail=True, max_points=512)
    old = _without_env_options(new, str(tmp_path / "old.zip"))
    assert "env_options" in saved_data(new)
    assert "env_options" not in saved_data(old)
    assert model_env_options(old, steps=100) == {"trail": True, "time_feature": True, "time_horizon": 100}
    assert Rainbow.load(old, buffer_size=1).observation_space == Rainbow.load(new, buffer_size=1).observation_space


def test_the_shipped_agent_records_its_options():
    assert "env_options" in saved_data(PRETRAINED)
    options = model_env_options(PRETRAINED, steps=100)
    assert {k: options[k] for k in ("trail", "time_feature", "time_horizon")} == \
        {"trail": True, "time_feature": True, "time_horizon": 100}


class _Boom:
    def __reduce__(self):
        return (os.system, (f"touch {_Boom.marker}",))


def test_reading_options_never_unpickles(tmp_path):
    _Boom.marker = str(tmp_path / "ran")
    evil = base64.b64encode(pickle.dumps(_Boom())).decode()
    data = {"observation_space": {":type:": "x", ":serialized:": evil, "_shape": [193, 11]},
            "policy_class": {":type:": "x", ":serialized:": evil}}
    path = tmp_path / "crafted.zip"
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("data", json.dumps(data))
    assert model_env_options(str(path)) == {"trail": False, "time_feature": False}
    assert not os.path.exists(_Boom.marker)


@pytest.mark.parametrize("content, match", [(None, "does not exist"), (b"not a zip", "not an SB3 model zip")])
def test_a_missing_or_foreign_file_is_a_clear_error(tmp_path, content, match):
    path = tmp_path / "m.zip"
    if content is not None:
        path.write_bytes(content)
    with pytest.raises(ValueError, match=match):
        model_env_options(str(path))


def test_one_merge_of_env_options_for_every_caller(tmp_path):
    """The shipped section's options, the user's over them, the model's where the user says nothing."""
    import shutil

    from sb3_pointcloud.model_files import EPISODE_KEYS, model_env_options, play_env_kwargs

    model = os.path.join(os.path.dirname(__file__), "..", "..", "pretrained", "rainbow", "SearchCoverage-v0_1",
                         "SearchCoverage-v0.zip")
    shutil.copy(model, tmp_path / "m.zip")
    recorded = model_env_options(str(tmp_path / "m.zip"), 100)
    assert play_env_kwargs({"trail": False}, str(tmp_path / "m.zip"), 100)["trail"] is False  # the user's word wins
    merged = play_env_kwargs({"max_episode_steps": 65, "time_horizon": 65, "sensor_resolution": (80, 48)},
                             str(tmp_path / "m.zip"), 100, base={"n_targets": 3, "sensor_resolution": (8, 6)},
                             drop=EPISODE_KEYS)
    assert merged == {"n_targets": 3, "sensor_resolution": (80, 48), **recorded} and merged["time_horizon"] == 100
    assert play_env_kwargs({"a": 1}, "no/such.zip") == {"a": 1}  # not a model file: nothing added
