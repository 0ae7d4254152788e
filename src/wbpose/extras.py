"""Optional packages and the pip extras that install them, checked before the work that needs them.

wbpose's own dependencies cover training, playing and exporting; a few arguments need more:
``plot=true`` matplotlib, ``video_file=*.mp4`` an ffmpeg encoder, ``agent.logger=wandb`` the
wandb client. A command checks those with ``require`` while it checks its arguments, so that a
missing package is one line and exit status 2 before a rollout or a training run, not an
ImportError after it. ``EXTRAS`` says which extra of pyproject.toml installs each module (a test
checks that the extras list them).
"""

from __future__ import annotations

import importlib

from wbpose.errors import ConfigError

EXTRAS: dict[str, tuple[str, str]] = {
    "matplotlib": ("matplotlib", "plot"),
    "PIL": ("pillow", "video"),
    "imageio": ("imageio", "video"),
    "imageio_ffmpeg": ("imageio-ffmpeg", "video"),
    "wandb": ("wandb", "wandb"),
    "onnxruntime": ("onnxruntime", "onnx"),
}
"""Import name -> (pip distribution, the wbpose extra that installs it)."""


def missing(module: str) -> str | None:
    """None when ``module`` imports; else why not ("not installed", or the import's own error
    for a package that is installed but broken, e.g. a missing shared library)."""
    try:
        importlib.import_module(module)
    except ModuleNotFoundError as exc:
        if exc.name is not None and module.split(".")[0] != exc.name.split(".")[0]:
            return f"cannot be imported ({exc})"  # installed, but one of its own imports is missing
        return "is not installed"
    except ImportError as exc:
        return f"cannot be imported ({exc})"
    return None


def require(module: str | tuple[str, ...], for_what: str) -> None:
    """ConfigError ``<for_what> needs <package>, which is not installed: pip install ...``
    unless ``module`` imports (a tuple: any one of them, the first being the one to install).
    The message names the pip extra of ``EXTRAS`` and the package alone."""
    modules = (module,) if isinstance(module, str) else tuple(module)
    reasons = [missing(m) for m in modules]
    if any(reason is None for reason in reasons):
        return
    package, extra = EXTRAS.get(modules[0], (modules[0].replace("_", "-"), ""))
    how = f"pip install {package}"
    if extra:
        # wbpose installs from a clone (README), so the extra is the clone's, not a PyPI name
        how = f"pip install -e '.[{extra}]' in wbpose's clone (or {how})"
    raise ConfigError(f"{for_what} needs {package}, which {reasons[0]}: {how}")
