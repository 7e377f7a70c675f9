"""User-facing errors.

An :class:`MtrmapError` is a problem with the user's input or environment, phrased for a person:
what was wrong, what was expected, what to do. The CLI prints it on one line and exits non-zero;
any other exception is a bug and keeps its traceback.
"""


class MtrmapError(Exception):
    """A bad input or missing dependency, with a message that says how to fix it."""


class MissingArgumentError(MtrmapError):
    """A file format lacks information (resolution, height range) the caller must supply."""


class UnknownFormatError(MtrmapError):
    """A path whose format no reader understands."""


# Optional packages and the extra that installs each (pyproject.toml).
EXTRAS = {
    "torch": "train",
    "safetensors": "train",
    "onnx": "train",
    "mujoco": "sim",
    "pyarrow": "sim",
    "xacro": "sim",
    "ray": "cluster",
    "rdata": "rdata",
    "rclpy": "ros2",
}


def missing_extra(package: str, extra: str | None = None) -> MtrmapError:
    """The error for an optional dependency that is not installed."""
    extra = extra or EXTRAS[package]
    return MtrmapError(
        f"this feature needs the optional package '{package}': "
        f"install it with  pip install 'mtrmap[{extra}]'  (in a clone of mtrmap: "
        f"pip install '.[{extra}]')"
    )
