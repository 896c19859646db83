"""High-level learners behind one registry (``policies.methods.registry``): MTGC-DT (``mtgc_dt``),
BC and filtered BC (``bc``), HAC offline and online (``hac_offline``, ``hac_online``), discrete CQL
(``cql``); one checkpoint format for all (``policies.methods.checkpoint``); methods of other
packages come in through the entry-point group ``dthrl.methods``, ``DTHRL_IMPORT`` or ``dthrl
--import`` (``policies.methods.outside``)."""

from policies.methods import bc, cql, hac, hac_rearrange, mtgc_dt  # noqa: F401  (register the built-in methods)
from policies.methods.checkpoint import load_checkpoint
from policies.methods.registry import ContenderSpec, Method, get_method, method_names, register, registered_methods
from policies.models.policy import MacroPolicy


def load_policy(path: str) -> MacroPolicy:
    """The greedy policy of the checkpoint file ``path``, whatever method wrote it, acting with
    the decoding rule the file names (``export_checkpoint``'s ``skip_refused``)."""
    from policies.models.policy import SkipRefused

    ckpt = load_checkpoint(path)
    policy = get_method(ckpt["kind"]).load_policy(ckpt)
    return SkipRefused(policy) if (ckpt.get("decoding") or {}).get("skip_refused") else policy


__all__ = ["ContenderSpec", "Method", "get_method", "load_checkpoint", "load_policy", "method_names", "register",
           "registered_methods"]
