"""Human-readable text report of an analysis (the CLI's default output).

It reads the same dictionary as ``--json`` so that both outputs always agree and
driftless and drift analyses share one printer.
"""

from __future__ import annotations

__all__ = ["format_report"]


def _vec(xs) -> str:
    return "(" + ", ".join(str(x) for x in xs) + ")"


def format_report(doc: dict) -> str:
    """Format the dictionary of :meth:`Analysis.to_dict` as a text report."""
    out: list[str] = []
    add = out.append
    add(f"Model: {doc['name']} ({doc['kind']})")
    add(f"  states  q = {_vec(doc['states'])}")
    add(f"  inputs  v = {_vec(doc['inputs'])}")
    if doc.get("parameters"):
        add("  parameters: " + ", ".join(f"{k} = {v}" for k, v in doc["parameters"].items()))
    add("  setpoint p: " + ", ".join(f"{k} = {v}" for k, v in doc["setpoint"].items()))
    if "growth_vector" in doc:
        add("")
        add("Lie algebra at p")
        add(f"  growth vector          {_vec(doc['growth_vector'])}")
        add(f"  degree of nonholonomy  {doc['degree_of_nonholonomy']}")
        add(f"  point is               {'regular' if doc['regular'] else 'SINGULAR (growth vector jumps nearby)'}")
        add(f"  adapted frame          {', '.join(doc['frame'])}")
        add("")
        add("Privileged coordinates (order verified = weight)")
        for z, e, w, o in zip(doc["privileged_symbols"], doc["privileged_coordinates"], doc["weights"], doc["orders"]):
            add(f"  {z} = {e}    w = {w}, ord_p = {o}")
    add("")
    add("Homogeneous approximation h")
    names = doc.get("privileged_symbols", doc["states"])
    for z, h in zip(names, doc["approximation"]):
        add(f"  d{z}/dt = {h}")
    hom = doc["homogeneity"]
    add(f"  homogeneity (Definition 2.1): r = {_vec(hom['r'])}, s = {_vec(hom['s'])}, tau = {hom['tau']}")
    res = doc["residual"]
    add("")
    add("Residual R = f - h (condition (4))")
    for z, c, o in zip(names, res["components"], res["orders"]):
        add(f"  R[{z}] = {c}" + ("" if o is None else f"    lowest power of alpha: {o}"))
    add(f"  eta = {res['eta']}")
    cert = res.get("certificate")
    if cert:
        add(f"  certified (interval arithmetic): rho = {cert['rho_exact']}, eta = {cert['eta']}, M = {cert['M']:.4g}, "
            f"M_i = {_vec('0' if m is None else f'{m:.4g}' for m in cert['components'])}")
    if "candidates" in doc and doc["candidates"]:
        add("")
        add("Candidates (best first)")
        for c in doc["candidates"]:
            add(f"  r = {_vec(c['r'])}, s = {_vec(c['s'])}, tau = {c['tau']}, d = {c['d']}")
    cost = doc["stage_cost"]
    add("")
    add(f"Stage cost (7), d = {cost['d']}")
    add(f"  l = {cost['expression']}")
    if cost["in_states"] != cost["expression"]:
        add(f"    = {cost['in_states']}   (in the model's states)")
    ext = doc.get("extension")
    if ext:
        add("")
        add("Second-order extension (5), Proposition 3.1")
        add(f"  states x = {_vec(ext['states'])}, inputs u = {_vec(ext['inputs'])}")
        add(f"  hbar = {_vec(ext['approximation'])}")
        add(f"  rbar = {_vec(ext['r'])}, sbar = {_vec(ext['s'])}, tau = {ext['tau']}")
        add(f"  stage cost, d = {ext['stage_cost']['d']}:")
        add(f"  l = {ext['stage_cost']['expression']}")
        if ext["stage_cost"]["in_states"] != ext["stage_cost"]["expression"]:
            add(f"    = {ext['stage_cost']['in_states']}   (in the model's states)")
    return "\n".join(out)
