"""System identification: SI over a candidate set Φ, the OSI baseline, preference losses.

Import the modules themselves (`core.sysid.models`, `.losses`, `.finetune`, ...): this
package stays empty so that `core.sysid.config` loads without torch.
"""
