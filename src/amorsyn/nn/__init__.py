"""Networks: MLP and convolutional blocks, standardization, box-bounded, projected and latent outputs."""

from __future__ import annotations

from typing import TYPE_CHECKING

from .._exports import lazy_exports

if TYPE_CHECKING:
    from .convnets import ConvDecoder, ConvSurrogate, density_filter_kernel, density_filtered
    from .latent import LatentDecoder, LatentOutput, PCADesignSpace, latent_mlp
    from .nets import (
        BoxOutput,
        ConditionedMLP,
        Reshape,
        Standardize,
        as_float64,
        flat_size,
        frozen,
        mlp,
        predict,
        standardized_mlp,
    )
    from .projection import FilteredProjection, heaviside_projection

__getattr__, __dir__ = lazy_exports(
    __name__,
    {
        "Standardize": "nets",
        "BoxOutput": "nets",
        "Reshape": "nets",
        "mlp": "nets",
        "flat_size": "nets",
        "standardized_mlp": "nets",
        "frozen": "nets",
        "predict": "nets",
        "as_float64": "nets",
        "ConditionedMLP": "nets",
        "ConvSurrogate": "convnets",
        "ConvDecoder": "convnets",
        "density_filter_kernel": "convnets",
        "density_filtered": "convnets",
        "heaviside_projection": "projection",
        "FilteredProjection": "projection",
        "PCADesignSpace": "latent",
        "LatentOutput": "latent",
        "LatentDecoder": "latent",
        "latent_mlp": "latent",
    },
)

__all__ = [
    "BoxOutput",
    "ConditionedMLP",
    "ConvDecoder",
    "ConvSurrogate",
    "FilteredProjection",
    "LatentDecoder",
    "LatentOutput",
    "PCADesignSpace",
    "Reshape",
    "Standardize",
    "as_float64",
    "density_filter_kernel",
    "density_filtered",
    "flat_size",
    "frozen",
    "heaviside_projection",
    "latent_mlp",
    "mlp",
    "predict",
    "standardized_mlp",
]
