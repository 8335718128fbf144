"""The policy zoo: trained policies shipped with the package (``zoo:NAME`` wherever a policy is named).
The entries are the ``*.safetensors`` files of this folder; :mod:`agents.zoo.registry` lists, checks
and loads them."""
