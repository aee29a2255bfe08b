"""In-project wrappers of other optimisation libraries, registered as entry-point plugins.

``ngopt`` (nevergrad's NGOpt), ``optuna-tpe`` and ``optuna-cmaes`` (optuna's TPE and CMA-ES
samplers) are what a user would pick instead of this project's methods. They reach the registry
exactly as a third party's plugin does, through the ``mount_env.optimizers`` entry points in
``pyproject.toml``, and their libraries come with the extra
``pip install 'mount-env[extra-optimizers]'``. Without it they are absent from
``optimizers.available()``, and naming one says what to install. Nothing here is imported by
``import optimizers``: the modules are loaded only through their entry points.
"""
