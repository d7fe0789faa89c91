# One image for the robot simulator, the learner and the API gateway: the
# command picks the service (`tendril sim`, `tendril learner`, `tendril api`),
# as deploy/docker-compose.yml does. Build it from the repository root:
#
#   docker build -f deploy/Dockerfile -t tendril:local .
#
# Debian 13 (trixie) because SAPIEN renders on the CPU through Mesa's lavapipe,
# and needs a Mesa of 24.3 or later (VK_KHR_external_semaphore_fd); trixie's
# own mesa-vulkan-drivers is 25.x, Debian 12's is too old.
ARG PYTHON_IMAGE=python:3.12-slim-trixie

# ---- the project as a wheel (not editable: the image needs no source tree) ----
FROM ${PYTHON_IMAGE} AS wheel
# a label to find this stage's image by once the runtime image is built (it is left untagged)
LABEL tendril.build-stage=wheel
WORKDIR /src
# only what the wheel is built from, so that editing tests or docs rebuilds nothing
COPY pyproject.toml README.md ./
# The runtime dependencies alone, for a layer of the runtime image that only a
# change of them rebuilds (not a code change, nor one of the test extras).
RUN mkdir /deps && python -c "import tomllib; deps = tomllib.load(open('pyproject.toml', 'rb'))['project']['dependencies']; \
open('/deps/requirements.txt', 'w').write('\n'.join(deps) + '\n')"
COPY src ./src
COPY services ./services
COPY scenarios ./scenarios
RUN pip wheel --no-cache-dir --no-deps --wheel-dir /wheels . \
 # package data the services open at run time: fail here, not in a container
 && python -c "import sys, zipfile; names = zipfile.ZipFile(sys.argv[1]).namelist(); \
need = ['tendril/scenarios/planar.json', 'tendril/scenarios/features/planar-paper.json', \
'tendril/experiments/paper_table1.json', 'tendril/api/web/page.html', 'tendril/api/web/style.css']; \
missing = [n for n in need if n not in names]; sys.exit(f'wheel lacks {missing}' if missing else 0)" /wheels/tendril-*.whl

# ---- the runtime image ----
FROM ${PYTHON_IMAGE}
LABEL org.opencontainers.image.title="tendril" \
      org.opencontainers.image.description="Tendril: SAPIEN robot simulator, actor-critic learner and policy registry" \
      org.opencontainers.image.licenses="Apache-2.0"

# lavapipe (the Vulkan driver in mesa-vulkan-drivers) and the Vulkan loader;
# libx11-6 because SAPIEN's Python module links libX11 even when it never opens a window.
RUN apt-get update \
 && apt-get install -y --no-install-recommends mesa-vulkan-drivers libvulkan1 libx11-6 \
 && rm -rf /var/lib/apt/lists/*

ENV PYTHONUNBUFFERED=1 \
    PYTHONDONTWRITEBYTECODE=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1

# The dependencies first, in a layer keyed on their list alone: a code change
# then rebuilds only the small layer of the wheel below.
COPY --from=wheel /deps/requirements.txt /tmp/tendril/requirements.txt
RUN pip install --no-cache-dir -r /tmp/tendril/requirements.txt \
 # sapien pulls opencv-python, the GUI build, which installs the same cv2
 # folder as opencv-python-headless (whichever came last owns it) and needs
 # libGL, which this image has not: remove it, then reinstall the headless
 # build at its own version over the files the removal took away.
 && headless="$(python -c 'import importlib.metadata as m; print(m.version("opencv-python-headless"))')" \
 && pip uninstall -y opencv-python \
 && pip install --no-cache-dir --no-deps --force-reinstall "opencv-python-headless==${headless}"

COPY --from=wheel /wheels /tmp/tendril/wheels
# --no-deps: the dependencies are in already, and resolving them again would
# bring opencv-python back (sapien asks for it).
RUN pip install --no-cache-dir --no-deps /tmp/tendril/wheels/tendril-*.whl \
 && rm -rf /tmp/tendril

# A fixed uid, so that the named volumes keep their owner across rebuilds.
# The folders the volumes mount on exist here, owned by that user: Docker
# copies a folder's owner into an empty named volume the first time it mounts it.
# (--no-log-init: a large uid would otherwise give a huge sparse /var/log/lastlog)
RUN useradd --uid 10001 --user-group --no-log-init --no-create-home --home-dir /var/lib/tendril \
      --shell /usr/sbin/nologin tendril \
 && mkdir -p /var/lib/tendril/registry /var/lib/tendril/runs \
 && chown -R tendril:tendril /var/lib/tendril \
 # mount points of the certificate volumes (docker-compose.yml): a new named
 # volume takes the owner of its mount point, so the certs service can write
 && mkdir -p /pki/ca /pki/router /pki/robot /pki/learner /pki/gateway /pki/operator /pki/observer /certs \
 && chown -R tendril:tendril /pki /certs
USER tendril
WORKDIR /var/lib/tendril

# Fail the build, not the first container, when the image cannot work: the
# three native modules import, cv2 is the headless build alone, the command
# and its services are installed, and SAPIEN renders a scenario on the CPU
# (lavapipe) as this user (about 10 s).
RUN python -c "import importlib.metadata as m, cv2, sapien, zenoh; \
names = {d.metadata['Name'].lower() for d in m.distributions()}; \
assert 'opencv-python' not in names, 'opencv-python (GUI) is installed'; \
print('cv2', cv2.__version__, 'sapien', sapien.__version__, 'zenoh', m.version('eclipse-zenoh'))" \
 && tendril sim --help >/dev/null && tendril learner --help >/dev/null && tendril api --help >/dev/null \
 && tendril snapshot --scenario planar --out /tmp/render-check && rm -rf /tmp/render-check

# the API gateway's port (TENDRIL_API_PORT); the others only connect out, to the router
EXPOSE 8000
CMD ["tendril", "--help"]
