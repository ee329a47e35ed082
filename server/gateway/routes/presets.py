"""The core's transfer-function presets, for 8- or 16-bit data."""
from __future__ import annotations

from fastapi import APIRouter

from ..deps import PresetsDep
from ..errors import invalid

router = APIRouter(prefix="/presets", tags=["transfer functions"])


def check_bits(bits: int) -> int:
    if bits not in (8, 16):
        raise invalid("bits must be 8 or 16")
    return bits


@router.get("")
async def list_presets(presets: PresetsDep, bits: int = 8):
    return {"presets": presets.all(check_bits(bits))}


@router.get("/{name}")
async def get_preset(name: str, presets: PresetsDep, bits: int = 8):
    return presets.get(name, check_bits(bits))
