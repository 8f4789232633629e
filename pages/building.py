"""Building: pick a bundled building or upload a model (IDF/epJSON) with its weather (EPW)."""

from __future__ import annotations

import math

import pandas as pd
import streamlit as st

from bsel.app.context import load_inputs, require
from bsel.app.frame import page_guard
from bsel.app.loaders import cached_model
from bsel.app.state import BuildingChoice, get_building_choice, get_settings, session_dir, set_building_choice
from bsel.app.ui import show_error
from bsel.app.uploads import MODEL_TYPES, WEATHER_TYPES, UploadError, save_upload
from bsel.buildings import BUILDING_KEYS, get_building, list_buildings

_FLASH = "bsel_building_flash"


def _on_bundled_change() -> None:
    set_building_choice(BuildingChoice(st.session_state["building_key_select"]))


def _use_upload(model_file, weather_file, north_axis: float) -> None:
    settings = get_settings()
    folder = session_dir() / "building"
    try:
        if model_file is None or weather_file is None:
            raise UploadError("upload both the model (.idf or .epJSON) and its weather file (.epw)")
        model_path = save_upload(
            model_file.name, model_file.getvalue(), folder, allowed=MODEL_TYPES, max_bytes=settings.max_model_bytes
        )
        weather_path = save_upload(
            weather_file.name,
            weather_file.getvalue(),
            folder,
            allowed=WEATHER_TYPES,
            max_bytes=settings.max_model_bytes,
        )
        get_building(model_path, weather_path, north_axis)  # checks the pair
        with st.spinner("Reading the model and finding its VAV reheat zones..."):
            model = cached_model(str(model_path))
        if not model.zones:
            raise UploadError(f"{model_file.name}: no VAV zones with reheat terminals were found")
    except Exception as exc:  # noqa: BLE001 - every problem of an upload is the user's to fix: show it
        show_error(exc, "The uploaded building cannot be used")
        return
    set_building_choice(BuildingChoice("custom", str(model_path), str(weather_path), float(north_axis)))
    st.session_state[_FLASH] = f"Using {model_file.name} with {weather_file.name}: {len(model.zones)} VAV zones."
    st.rerun()


def _render() -> None:
    st.title("Building")
    if _FLASH in st.session_state:
        st.success(st.session_state.pop(_FLASH))
    current = get_building_choice()
    specs = {s.key: s for s in list_buildings()}
    mode = st.radio(
        "Source",
        ["Bundled building", "Upload a model"],
        index=1 if current.custom else 0,
        horizontal=True,
        key="building_mode",
    )
    if mode == "Bundled building":
        if "building_key_select" not in st.session_state or current.custom:
            st.session_state["building_key_select"] = current.key if not current.custom else BUILDING_KEYS[0]
        st.selectbox(
            "Bundled building",
            BUILDING_KEYS,
            format_func=lambda k: f"{k}: {specs[k].description}",
            key="building_key_select",
            on_change=_on_bundled_change,
        )
        if current.custom:
            st.button("Use this bundled building", on_click=_on_bundled_change)
    else:
        settings = get_settings()
        st.caption(
            f"Model: .idf or .epJSON up to {settings.max_model_mb:g} MB; weather: .epw up to "
            f"{settings.max_model_mb:g} MB. Files stay in this session's private folder; they are read, never run."
        )
        c1, c2 = st.columns(2)
        limit = max(1, math.ceil(settings.max_model_mb))  # the browser refuses larger files
        model_file = c1.file_uploader(
            "EnergyPlus model", type=list(MODEL_TYPES), key="model_upload", max_upload_size=limit
        )
        weather_file = c2.file_uploader(
            "Weather file", type=list(WEATHER_TYPES), key="weather_upload", max_upload_size=limit
        )
        north = st.number_input("Extra rotation of the building (degrees)", value=0.0, step=15.0, key="north_axis")
        if st.button("Use this building", type="primary"):
            _use_upload(model_file, weather_file, north)

    inputs = load_inputs("model")
    if not require(inputs, "model"):
        return
    model = inputs.model
    spec = inputs.building.spec()
    st.subheader(f"{inputs.building.label}: {spec.description}")
    c = st.columns(4)
    c[0].metric("VAV zones", len(model.zones))
    c[1].metric("Air loops", len(model.air_loops))
    c[2].metric("Floor area (m2)", f"{model.floor_area_m2:,.0f}")
    c[3].metric("Rotation (deg)", f"{spec.north_axis_deg:g}")
    if inputs.building.custom:  # the user's own files, by the names they uploaded
        st.caption(f"Model and weather uploaded: {inputs.building.label.removeprefix('custom: ')}")
    zones = pd.DataFrame(
        [
            {
                "zone": z.name,
                "air loop": z.air_loop,
                "reheat coil": z.reheat_coil_type,
                "floor area (m2)": round(z.floor_area_m2, 1),
                "min flow input": z.min_flow_method,
                "min flow fraction": z.min_flow_fraction,
                "occupied": z.has_people,
            }
            for z in model.zones
        ]
    )
    st.markdown("**Zones**")
    st.dataframe(zones, hide_index=True, width="stretch")
    loops = pd.DataFrame(
        [
            {
                "air loop": name,
                "zones": len(loop.zones),
                "cooling coils": ", ".join(n for _, n in loop.cooling_coils),
                "fans": ", ".join(n for _, n in loop.fans),
            }
            for name, loop in model.air_loops.items()
        ]
    )
    st.markdown("**Air loops**")
    st.dataframe(loops, hide_index=True, width="stretch")


with page_guard("Building"):
    _render()
