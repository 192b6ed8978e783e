# Built by deploy/build-image.sh from a root filesystem it assembles (no base image to pull).
FROM scratch
COPY . /
ENV PATH=/usr/local/bin \
    FETCHRL_ASSETS=/opt/fetchrl/assets \
    FETCHRL_RUN_DIR=/var/lib/fetchrl/run
WORKDIR /var/lib/fetchrl
ENTRYPOINT ["/usr/local/bin/fetchrl"]
CMD ["--help"]
