# The compose stack over mutual TLS, with the router's access control: an override of
# compose.yaml. Every role presents its own certificate (its common name is its identity), the
# router refuses links without a certificate of the deployment's authority and filters every
# message (docs/protocol.md, "Identities and access control"). The router's port, published on
# 127.0.0.1 of the host, then takes only TLS clients with a certificate: operators on other
# machines connect to it with `--connect tls/HOST:PORT --tls-dir DIR`.
#
#   deploy/tls/gen-certs.sh deploy/tls/certs     # CA, router (valid for router, localhost, 127.0.0.1), roles, worker-w1..w3, alice bob carol
#   chmod 0640 deploy/tls/certs/{router,coordinator,archiver,worker-w1,worker-w2,gateway,alice,bob,carol}-key.pem
#   chgrp 10001 deploy/tls/certs/{router,coordinator,archiver,worker-w1,worker-w2,gateway,alice,bob,carol}-key.pem   # as root; or see CORRAL_CERTS_GID
#   docker-compose -p corral -f deploy/compose.yaml -f deploy/compose.tls.yaml up -d \
#     router coordinator worker worker-w2 archiver
#
# Each worker host has its own certificate (`worker-<id>`), so one stolen key is one worker: the
# workers are two fixed services here, `worker` (id w1) and `worker-w2` (id w2), not replicas of
# one (`--scale worker=N` would start N workers with id w1). For a third, copy `worker-w2`
# with id w3 and certificate worker-w3, and add w3 to the router's --acl-worker.
#
# deploy/tls-demo.sh runs all of it and checks it from the host; deploy/README.md has the
# details, and a known problem: TLS links close and reopen now and then (Zenoh 1.10.2), which
# makes the bots' run over TLS several times slower than over TCP (sessions are reassigned).
# Settings from the environment (besides those of compose.yaml):
#   CORRAL_CERTS      the directory gen-certs.sh wrote (default deploy/tls/certs; relative paths
#                     are relative to deploy/)
#   CORRAL_CERTS_GID  a group that may read the mounted private keys, added to every container's
#                     groups (default 10001, the image's own group). gen-certs.sh writes keys
#                     0600 for their owner, and the containers run as uid 10001: make the keys
#                     0640 and give them this group (`chgrp 10001` needs root; without root,
#                     keep your own group and set CORRAL_CERTS_GID="$(id -g)").
#
# Each container mounts, read-only, only ca.pem and its own certificate and key at /certs
# (the bots: those of their operators): a worker cannot present the coordinator's key nor
# another worker's, and ca-key.pem never enters a container. Mounts use the long syntax, so a
# missing file fails `up` instead of being created as an empty directory. Every link is tls/,
# so compose.yaml's CORRAL_INSECURE is switched off again: a plain link left anywhere would
# be refused instead of silently allowed.

x-certs-gid: &certs-gid
  group_add: ["${CORRAL_CERTS_GID:-10001}"]

x-secure: &secure
  CORRAL_INSECURE: "false"

x-ca: &ca
  type: bind
  source: ${CORRAL_CERTS:-./tls/certs}/ca.pem
  target: /certs/ca.pem
  read_only: true

services:
  router:
    <<: *certs-gid
    # The compose config is read only for its operator registry (the ids --access-control
    # admits) and its Zenoh settings; the router ignores its [bus] connect, written for clients.
    # --acl-worker names the workers below (each presents worker-<id>).
    environment: *secure
    command:
      - router
      - --config
      - /etc/corral/compose/${CORRAL_COMPOSE_CONFIG:-corral.toml}
      - --listen
      - tls/0.0.0.0:7447
      - --zenoh-config
      - /etc/corral/compose/zenoh.json5
      - --tls-dir
      - /certs
      - --access-control
      - --acl-worker
      - w1,w2
    volumes:
      - *ca
      - { type: bind, source: "${CORRAL_CERTS:-./tls/certs}/router.pem", target: /certs/router.pem, read_only: true }
      - { type: bind, source: "${CORRAL_CERTS:-./tls/certs}/router-key.pem", target: /certs/router-key.pem, read_only: true }
    healthcheck:
      # 127.0.0.1 is in the router certificate's names; the identity defaults to `router`.
      test: ["CMD", "/usr/local/bin/corral", "health", "router", "--connect", "tls/127.0.0.1:7447", "--tls-dir", "/certs", "--timeout-s", "3"]

  coordinator:
    <<: *certs-gid
    environment: *secure
    command: ["coordinator", "--connect", "tls/router:7447", "--tls-dir", "/certs"]
    volumes:
      - *ca
      - { type: bind, source: "${CORRAL_CERTS:-./tls/certs}/coordinator.pem", target: /certs/coordinator.pem, read_only: true }
      - { type: bind, source: "${CORRAL_CERTS:-./tls/certs}/coordinator-key.pem", target: /certs/coordinator-key.pem, read_only: true }
    healthcheck:
      test: ["CMD", "/usr/local/bin/corral", "health", "coordinator", "--connect", "tls/router:7447", "--tls-dir", "/certs", "--timeout-s", "3"]

  # Worker w1 presents worker-w1 and may serve only corral/v1/worker/w1/control; the health
  # check names the id and the identity (its default identity is the role's name).
  worker:
    <<: *certs-gid
    environment: *secure
    command: ["worker", "--id", "w1", "--connect", "tls/router:7447", "--tls-dir", "/certs"]
    volumes:
      - *ca
      - { type: bind, source: "${CORRAL_CERTS:-./tls/certs}/worker-w1.pem", target: /certs/worker-w1.pem, read_only: true }
      - { type: bind, source: "${CORRAL_CERTS:-./tls/certs}/worker-w1-key.pem", target: /certs/worker-w1-key.pem, read_only: true }
    healthcheck:
      test: ["CMD", "/usr/local/bin/corral", "health", "worker", "--id", "w1", "--connect", "tls/router:7447", "--tls-dir", "/certs", "--identity", "worker-w1", "--timeout-s", "3"]

  # Worker w2: compose.yaml's worker service, written out (an override file cannot reuse its
  # anchors), with its own id and certificate.
  worker-w2:
    <<: *certs-gid
    image: ${CORRAL_IMAGE:-corral:latest}
    restart: on-failure
    environment:
      CORRAL_CONFIG: /etc/corral/compose/${CORRAL_COMPOSE_CONFIG:-corral.toml}
      CORRAL_INSECURE: "false"
    command: ["worker", "--id", "w2", "--connect", "tls/router:7447", "--tls-dir", "/certs"]
    volumes:
      - ./compose:/etc/corral/compose:ro
      - worker-spool:/var/lib/corral/spool
      - *ca
      - { type: bind, source: "${CORRAL_CERTS:-./tls/certs}/worker-w2.pem", target: /certs/worker-w2.pem, read_only: true }
      - { type: bind, source: "${CORRAL_CERTS:-./tls/certs}/worker-w2-key.pem", target: /certs/worker-w2-key.pem, read_only: true }
    depends_on:
      router:
        condition: service_healthy
      archiver:
        condition: service_started
      coordinator:
        condition: service_started
    stop_grace_period: 30s
    healthcheck:
      test: ["CMD", "/usr/local/bin/corral", "health", "worker", "--id", "w2", "--connect", "tls/router:7447", "--tls-dir", "/certs", "--identity", "worker-w2", "--timeout-s", "3"]
      interval: 5s
      timeout: 5s
      retries: 10
      start_period: 5s

  archiver:
    <<: *certs-gid
    environment: *secure
    command: ["archiver", "--connect", "tls/router:7447", "--tls-dir", "/certs"]
    volumes:
      - *ca
      - { type: bind, source: "${CORRAL_CERTS:-./tls/certs}/archiver.pem", target: /certs/archiver.pem, read_only: true }
      - { type: bind, source: "${CORRAL_CERTS:-./tls/certs}/archiver-key.pem", target: /certs/archiver-key.pem, read_only: true }
    healthcheck:
      test: ["CMD", "/usr/local/bin/corral", "health", "archiver", "--connect", "tls/router:7447", "--tls-dir", "/certs", "--timeout-s", "3"]

  # Each scripted operator presents its own certificate (identity = operator id): with other
  # operators in CORRAL_BOTS, mount their certificates and keys here too.
  bots:
    <<: *certs-gid
    environment: *secure
    command: ["bots", "--connect", "tls/router:7447", "--tls-dir", "/certs"]
    volumes:
      - *ca
      - { type: bind, source: "${CORRAL_CERTS:-./tls/certs}/alice.pem", target: /certs/alice.pem, read_only: true }
      - { type: bind, source: "${CORRAL_CERTS:-./tls/certs}/alice-key.pem", target: /certs/alice-key.pem, read_only: true }
      - { type: bind, source: "${CORRAL_CERTS:-./tls/certs}/bob.pem", target: /certs/bob.pem, read_only: true }
      - { type: bind, source: "${CORRAL_CERTS:-./tls/certs}/bob-key.pem", target: /certs/bob-key.pem, read_only: true }
      - { type: bind, source: "${CORRAL_CERTS:-./tls/certs}/carol.pem", target: /certs/carol.pem, read_only: true }
      - { type: bind, source: "${CORRAL_CERTS:-./tls/certs}/carol-key.pem", target: /certs/carol-key.pem, read_only: true }

  # The gateway acts for the operators whose browsers it serves (`gateway` may join and drive
  # every session, but serves nothing); its page stays plain HTTP on 127.0.0.1 of the host.
  gateway:
    <<: *certs-gid
    environment: *secure
    command: ["gateway", "--listen", "0.0.0.0:8090", "--connect", "tls/router:7447", "--tls-dir", "/certs"]
    volumes:
      - *ca
      - { type: bind, source: "${CORRAL_CERTS:-./tls/certs}/gateway.pem", target: /certs/gateway.pem, read_only: true }
      - { type: bind, source: "${CORRAL_CERTS:-./tls/certs}/gateway-key.pem", target: /certs/gateway-key.pem, read_only: true }
