"""The eye-hand model of Erez et al. (2011): what the eye and hands are, in CasADi expressions."""
