"""One registry: every policy alias of an algorithm maps back to that algorithm, and the zoo uses the registry."""

import pytest
from stable_baselines3.dqn.policies import DQNPolicy

from sb3_pointcloud.algorithms import ALGORITHMS, algorithm_for_policy
from sb3_pointcloud.zoo import ZOO_ALGOS


@pytest.mark.parametrize("name", sorted(ALGORITHMS))
def test_each_policy_alias_belongs_to_its_algorithm(name):
    cls = ALGORITHMS[name]
    assert cls.policy_aliases
    for alias, policy in cls.policy_aliases.items():
        assert algorithm_for_policy(policy) is cls, (name, alias)


def test_the_zoo_names_are_the_registrys_and_a_foreign_policy_is_refused():
    assert ZOO_ALGOS == ALGORITHMS
    assert algorithm_for_policy(DQNPolicy) is ALGORITHMS["masked_dqn"]
    with pytest.raises(ValueError, match="no algorithm of ours trains a 'int'"):
        algorithm_for_policy(int)
