# corral on one Docker host: a Zenoh router, the coordinator, N simulator workers, the archiver,
# scripted operators and, with `--profile gateway`, the web teleop gateway. Works with
# docker-compose 1.28+ (the `docker-compose` command) and with `docker compose`.
#
#   deploy/build-images.sh                                  # builds corral:latest, pulls nothing
#   docker-compose -p corral -f deploy/compose.yaml up --scale worker=2 --exit-code-from bots
#
# deploy/README.md has the details: volumes, health checks, reading the dataset out, the fault test.
#
# Settings from the environment (all optional):
#   CORRAL_IMAGE           image of every service (default corral:latest)
#   CORRAL_COMPOSE_CONFIG  file of deploy/compose/ every role but the router reads (corral.toml)
#   CORRAL_BOTS            the bots' operators, ID=TOKEN,… (the example tokens of config/corral.toml)
#   CORRAL_ROUTER_PORT, CORRAL_DASHBOARD_PORT, CORRAL_GATEWAY_PORT
#                          host ports on 127.0.0.1 for the router (7447), the coordinator's
#                          dashboard (8080) and the gateway (8090)

x-corral: &corral
  image: ${CORRAL_IMAGE:-corral:latest}
  # The image has no shell: health checks run the corral binary (`corral health …`).
  restart: on-failure

# Every role but the router: the compose configuration, mounted read-only. The roles talk
# plain TCP across the compose network (`tcp/router:7447`, not loopback), which corral refuses
# unless told it is meant: CORRAL_INSECURE (`--insecure` of every role, and of the health
# checks, which run with the container's environment). Such links are neither authenticated
# nor encrypted: keep this network to one trusted host, or use compose.tls.yaml.
x-config-env: &config-env
  CORRAL_CONFIG: /etc/corral/compose/${CORRAL_COMPOSE_CONFIG:-corral.toml}
  CORRAL_INSECURE: "true"

x-config-volume: &config-volume ./compose:/etc/corral/compose:ro

services:
  # `corral router` is Zenoh's router mode embedded in the corral binary: the same image as the
  # other roles, and the same Zenoh version as every client (a separately built zenohd would
  # have to be kept in step). It listens on every interface of the compose network, in plain
  # TCP: hence --insecure.
  router:
    <<: *corral
    command: ["router", "--listen", "tcp/0.0.0.0:7447", "--insecure", "--zenoh-config", "/etc/corral/compose/zenoh.json5"]
    volumes:
      - *config-volume
    ports:
      - "127.0.0.1:${CORRAL_ROUTER_PORT:-7447}:7447"
    healthcheck:
      test: ["CMD", "/usr/local/bin/corral", "health", "router", "--timeout-s", "3"]
      interval: 5s
      timeout: 5s
      retries: 10
      start_period: 5s

  coordinator:
    <<: *corral
    command: ["coordinator"]
    environment: *config-env
    volumes:
      - *config-volume
      - coordinator-state:/var/lib/corral/state
    ports:
      - "127.0.0.1:${CORRAL_DASHBOARD_PORT:-8080}:8080"
    depends_on:
      router:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "/usr/local/bin/corral", "health", "coordinator", "--timeout-s", "3"]
      interval: 5s
      timeout: 5s
      retries: 10
      start_period: 5s

  # Scale with `--scale worker=N`: no container_name and no id, so each replica takes its
  # container's host name as its worker id and spools in /var/lib/corral/spool/<id> of the
  # shared volume (directories never overlap). A worker restarted as the same container keeps
  # its id and delivers what its spool still holds.
  worker:
    <<: *corral
    command: ["worker"]
    environment: *config-env
    volumes:
      - *config-volume
      - worker-spool:/var/lib/corral/spool
    depends_on:
      router:
        condition: service_healthy
      # Not needed to start; listed so that `down`/`stop` stops workers first: they deliver
      # what they hold and report it while the archiver and the coordinator still run.
      archiver:
        condition: service_started
      coordinator:
        condition: service_started
    stop_grace_period: 30s
    healthcheck:
      test: ["CMD", "/usr/local/bin/corral", "health", "worker", "--timeout-s", "3"]
      interval: 5s
      timeout: 5s
      retries: 10
      start_period: 5s

  # The one writer of the dataset, and the only service that mounts its volume: workers hand
  # episodes over the bus and cannot write the dataset.
  archiver:
    <<: *corral
    command: ["archiver"]
    environment: *config-env
    volumes:
      - *config-volume
      - dataset:/var/lib/corral/data
    depends_on:
      router:
        condition: service_healthy
    stop_grace_period: 30s
    healthcheck:
      test: ["CMD", "/usr/local/bin/corral", "health", "archiver", "--timeout-s", "3"]
      interval: 5s
      timeout: 5s
      retries: 10
      start_period: 5s

  # Scripted operators, one process: the example operators of config/corral.toml with the
  # spread of profiles `corral up` uses. They stop when the coordinator has no more work (the
  # plan is met); `up --exit-code-from bots` then stops the stack with their exit code.
  bots:
    <<: *corral
    restart: "no"
    command: ["bots"]
    environment:
      <<: *config-env
      CORRAL_BOTS: ${CORRAL_BOTS:-alice=change-me-alice,bob=change-me-bob,carol=change-me-carol}
    volumes:
      - *config-volume
    depends_on:
      coordinator:
        condition: service_healthy
      archiver:
        condition: service_healthy
      worker:
        condition: service_healthy

  # The web teleop page: `--profile gateway`, then open http://127.0.0.1:8090/.
  gateway:
    <<: *corral
    profiles: ["gateway"]
    command: ["gateway", "--listen", "0.0.0.0:8090"]
    environment: *config-env
    volumes:
      - *config-volume
    ports:
      - "127.0.0.1:${CORRAL_GATEWAY_PORT:-8090}:8090"
    depends_on:
      router:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "/usr/local/bin/corral", "health", "http", "127.0.0.1:8090", "--timeout-s", "3"]
      interval: 5s
      timeout: 5s
      retries: 10
      start_period: 5s

volumes:
  # The dataset: mounted only into the archiver.
  dataset:
  # Worker spools, one directory per worker id: mounted only into workers.
  worker-spool:
  # The coordinator's SQLite state (sessions, counts): mounted only into the coordinator.
  coordinator-state:
