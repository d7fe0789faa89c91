import numpy as np
import pytest

from tendril.core.feature_table import FeatureTable, FeatureTableEnv
from tendril.files import load_scenario

PAPER_S_OBJ = {4: 0.05, 8: 0.36, 11: 1.0}  # S5, S9, S12 (Sec. IV.A)


@pytest.fixture(scope="session")
def planar():
    return load_scenario("planar")


@pytest.fixture(scope="session")
def spatial():
    return load_scenario("spatial")


def paper_feature_table(lattice) -> FeatureTable:
    s_obj = [PAPER_S_OBJ.get(k, 0.0) for k in range(lattice.n_states)]
    return FeatureTable(states=lattice.state_names, I_avg=[0.02 + 0.1 * s for s in s_obj], S_obj=s_obj)


@pytest.fixture(scope="session")
def paper_env(planar):
    lattice = planar.lattice()
    return FeatureTableEnv(lattice, paper_feature_table(lattice))


@pytest.fixture()
def random_spatial_env(spatial):
    lattice = spatial.lattice()
    rng = np.random.default_rng(5)
    s_obj = np.where(rng.random(lattice.n_states) < 0.15, rng.random(lattice.n_states), 0.0)
    table = FeatureTable(states=lattice.state_names, I_avg=list(rng.random(lattice.n_states) * 0.2),
                         S_obj=list(s_obj), blocked=[(3, 2), (40, 6), (77, 11)])
    return FeatureTableEnv(lattice, table, forbidden_states=[10, 60])
