# The corral image, built without pulling anything: deploy/build-images.sh assembles a root
# filesystem (the corral binary, exactly the shared libraries `ldd` lists for it with the dynamic
# loader, /etc/passwd and /etc/group with the unprivileged user corral, CA certificates, the
# config/ files) and builds this file with that directory as the context. No shell, no package
# manager: health checks run `corral health …`.
#
# deploy/Dockerfile.multistage is the same image built the conventional way (Rust builder stage,
# debian-slim runtime) for hosts that can pull from a registry. The runtime instructions below
# (ARG, LABEL, ENV, USER, WORKDIR, EXPOSE, VOLUME, STOPSIGNAL, HEALTHCHECK, ENTRYPOINT, CMD) must
# be the same, line for line, in both files: `deploy/build-images.sh --check` compares them.
FROM scratch

COPY rootfs/ /
# Writable state, owned by corral: a named volume mounted here starts with this owner.
COPY --chown=10001:10001 state/ /var/lib/corral/

ARG VERSION=dev
ARG REVISION=unknown
LABEL org.opencontainers.image.title="corral"
LABEL org.opencontainers.image.description="corral: collects robot demonstrations (router, coordinator, worker, archiver, teleop, gateway in one binary)"
LABEL org.opencontainers.image.licenses="Apache-2.0"
LABEL org.opencontainers.image.version="${VERSION}"
LABEL org.opencontainers.image.revision="${REVISION}"
ENV SSL_CERT_FILE=/etc/ssl/certs/ca-certificates.crt
USER 10001:10001
WORKDIR /var/lib/corral
EXPOSE 7447 8080 8090
STOPSIGNAL SIGTERM
ENTRYPOINT ["/usr/local/bin/corral"]
CMD ["--help"]
