# Used only with --use-conda / --software-deployment-method conda (e.g. on a cluster without the
# project installed). The local and CI runs use the environment wrinkleproc is pip-installed in.
channels:
  - conda-forge
dependencies:
  - python=3.11
  - pip
  - pip:
      - -e ../..
