"""Clusters: per zone, the elbow curve and chosen k, the policies in two dimensions coloured by cluster, the
cluster sizes, the representatives and their scores (steps 1-4 of the two-step selection)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import streamlit as st

from bsel.app.charts import cluster_scatter, cluster_sizes_bar, elbow_figure
from bsel.app.context import load_inputs
from bsel.app.frame import page_guard
from bsel.app.labels import policy_labels
from bsel.app.state import get_options
from bsel.app.views import current_selection, policy_metadata
from bsel.ope import method_label


def _render() -> None:
    st.title("Clusters")
    options = get_options()
    inputs = load_inputs()
    selection = current_selection(inputs, options)
    if selection is None:
        return
    zone = st.selectbox("Zone", list(selection.zones), key="clusters_zone")
    zs = selection.zones[zone]
    summary = zs.clustering_summary or {}
    label_step3 = method_label(options.step3_method)
    c = st.columns(4)
    c[0].metric("Clusters k", zs.n_clusters)
    c[1].metric("k chosen by", summary.get("k_source", "?"))
    c[2].metric("Kept cluster", zs.cluster)
    c[3].metric("Its size", zs.cluster_sizes[zs.cluster] if zs.cluster_sizes else 0)

    c1, c2 = st.columns(2)
    if summary.get("k_range"):
        c1.plotly_chart(
            elbow_figure(summary["k_range"], summary["inertia"], zs.n_clusters, summary.get("k_source", "")),
            width="stretch",
        )
    else:
        c1.info("Too few distinct policies for an elbow curve: one cluster.")
    c2.plotly_chart(cluster_sizes_bar(zs.cluster_sizes, zs.cluster), width="stretch")

    meta = policy_metadata(inputs)
    names = policy_labels(inputs.library.manifest)
    clus = zs.clustering
    if clus is not None:
        frame = pd.DataFrame(
            {
                "policy_id": inputs.library.ids,
                "pc1": clus.projection[:, 0],
                "pc2": clus.projection[:, 1],
                "cluster": clus.labels,
            }
        ).merge(meta, on="policy_id", how="left")
        frame.insert(0, "policy", frame["policy_id"].map(lambda p: names.get(p, p)))
        roles = np.full(len(frame), "member", dtype=object)
        roles[np.asarray(zs.representative_indices, dtype=int)] = "representative"
        roles[int(zs.policy_index)] = "selected"
        frame["role"] = roles
        evr = getattr(clus, "explained_variance_ratio", None)
        title = "Policies by their actions at the feature states (PCA)"
        if evr is not None and len(evr) == 2:
            title += f": {100 * float(np.sum(evr)):.0f} % of the variance"
        st.plotly_chart(cluster_scatter(frame, centroids=clus.centroid_projection, title=title), width="stretch")

    st.subheader("Clusters and their representatives")
    scores = pd.DataFrame(
        {
            "cluster": range(zs.n_clusters),
            "size": zs.cluster_sizes,
            f"mean {label_step3} score of representatives": zs.cluster_scores,
        }
    )
    scores["kept"] = scores["cluster"] == zs.cluster
    st.dataframe(scores, hide_index=True, width="stretch")
    reps = pd.DataFrame(
        {
            "cluster": zs.representative_clusters,
            "policy": [names.get(p, p) for p in zs.representatives],
            "policy_id": zs.representatives,
            f"{label_step3} score": zs.representative_scores,
        }
    ).merge(meta, on="policy_id", how="left")
    st.dataframe(reps, hide_index=True, width="stretch")
    with st.expander("Feature states (the last one is the zone's first logged state)"):
        from bsel.spaces import STATE_NAMES

        st.dataframe(pd.DataFrame(zs.feature_states, columns=list(STATE_NAMES)), width="stretch")


with page_guard("Clusters"):
    _render()
