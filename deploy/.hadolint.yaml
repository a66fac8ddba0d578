# hadolint settings for deploy/Dockerfile.* (deploy/validate.sh).
ignored:
  # Pinning Debian package versions breaks the build at the next point release,
  # when the archive drops the old version; the base image tag pins the release.
  - DL3008
