#!/bin/sh
# Build the contractflight image (deploy/Containerfile) with no image registry needed.
#   deploy/image.sh                 (what `make image` runs, after `make wheel`)
# Environment:
#   IMAGE       tag to build (localhost/contractflight:latest)
#   WHEELHOUSE  the build context: the project's wheel and its dependencies (build/wheelhouse)
#   BASE        base image; unset = the python image when a registry answers, else a Debian
#               base made here with debootstrap from the host's apt mirror (built once, kept
#               as localhost/debian-python:bookworm)
#   MIRROR      Debian mirror for debootstrap (default: the host's first apt source)
#   ENGINE      podman (default) or docker
set -eu
ENGINE=${ENGINE:-podman}
IMAGE=${IMAGE:-localhost/contractflight:latest}
WHEELHOUSE=${WHEELHOUSE:-build/wheelhouse}
REGISTRY_BASE=docker.io/library/python:3.11-slim
LOCAL_BASE=localhost/debian-python:bookworm
HERE=$(dirname "$0")

host_mirror() {
    { grep -hs '^URIs:' /etc/apt/sources.list.d/*.sources | awk '{print $2}'
      grep -hs '^deb ' /etc/apt/sources.list /etc/apt/sources.list.d/*.list | awk '{print $2}'
    } | grep -v security | head -n 1
}

# Debian bookworm minbase + python3 (3.11, the version the wheelhouse is built for) + venv;
# apt lists and caches, man pages, locales and docs (but the copyright files) removed.
build_local_base() {
    mirror=${MIRROR:-$(host_mirror)}
    rootfs=$(mktemp -d)
    trap 'rm -rf "$rootfs"' EXIT
    echo "image: no registry; building $LOCAL_BASE with debootstrap from ${mirror:-the default mirror}"
    debootstrap --variant=minbase --include=python3,python3-venv bookworm "$rootfs" ${mirror:+"$mirror"}
    rm -rf "$rootfs"/var/cache/apt/* "$rootfs"/var/lib/apt/lists/* "$rootfs"/usr/share/man/* \
           "$rootfs"/usr/share/info/* "$rootfs"/usr/share/locale/* "$rootfs"/var/log/*
    find "$rootfs"/usr/share/doc -type f ! -name copyright -delete
    tar -C "$rootfs" -c . | $ENGINE import --change 'CMD ["/bin/bash"]' - "$LOCAL_BASE"
    rm -rf "$rootfs"
    trap - EXIT
}

if [ -z "${BASE:-}" ]; then
    if $ENGINE image inspect "$REGISTRY_BASE" >/dev/null 2>&1 \
       || timeout 60 $ENGINE pull -q "$REGISTRY_BASE" >/dev/null 2>&1; then
        BASE=$REGISTRY_BASE
    else
        BASE=$LOCAL_BASE
        $ENGINE image inspect "$BASE" >/dev/null 2>&1 || build_local_base
    fi
fi
ls "$WHEELHOUSE"/contractflight-*.whl >/dev/null || { echo "no wheelhouse in $WHEELHOUSE: make wheel" >&2; exit 2; }
echo "image: $IMAGE from $BASE"
wheels_sha256=$(cat "$WHEELHOUSE"/*.whl | sha256sum | cut -d' ' -f1)
$ENGINE build --build-arg BASE="$BASE" --build-arg WHEELS_SHA256="$wheels_sha256" \
    -f "$HERE/Containerfile" -t "$IMAGE" "$WHEELHOUSE"
# Earlier builds' images (untagged now, labelled with another wheelhouse) go; this build's
# install stage stays as the cache of the next build of the same wheelhouse.
keep=$($ENGINE images -q --filter dangling=true --filter "label=org.contractflight.wheelhouse=$wheels_sha256" | tr "\n" " ")
for id in $($ENGINE images -q --filter dangling=true --filter label=org.contractflight.wheelhouse); do
    case " $keep " in *" $id "*) ;; *) $ENGINE rmi "$id" >/dev/null 2>&1 || true ;; esac
done
