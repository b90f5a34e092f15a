* circulation_reflex.inc - the four-chamber circulation (circulation.inc) with Ursino 1998's
* baroreflex closing every arm, at the closed loop's settled rest: the one copy of that
* state, shared by netlists/circulation_reflex.cir and the scenarios that start from the
* reflex-paced rest (hemorrhage.cir).
*
* Include it, then override after the include, as for circulation.inc:
*     .INCLUDE "lib/circulation_reflex.inc"
* REFLEX=1 with RFX_HEART=1 (circulation.inc's default): the reflex paces the cardiac phase
* and sets both ventricles' Emax, the peripheral resistances and the venous unstressed
* volumes (docs/cardio-models.md, "Reflex control" and "Scenarios on the full circulation").
* Initial state: the closed loop's periodic steady state at a beat start (phase 0), 5154 mL
* of blood as circulation.cir (320 beats from circulation.cir's state, found by
* tests/cardio/initial_state.py on hemorrhage.cir --param FRAC=0); the reflex's delay
* chains at their means there (RFX_STATE=1, each chain uniform: a few beats' small
* transient). The veins' PSV0, PEV0 are their pressures at the basal unstressed volumes
* (circulation.inc), so the blood volume is the same as circulation.cir's.
.INCLUDE "circulation.inc"

.PARAM REFLEX=1
.PARAM VLV0=126.02897 VRV0=113.61952 VLA0=64.203363 VRA0=55.505584 PSA0=92.489275
.PARAM QSA0=30.615419 PPER0=90.654556 PSV0=5.0281354 PEV0=5.3420136 PPA0=13.228336
.PARAM QPA0=33.149373 PPP0=12.4724 PPV0=5.8320001 RFX_Y=-203.52485 RFX_FES2=5.551339
.PARAM RFX_FES5=5.6913331 RFX_FEV=4.3527121 RFX_DE=1.3940994 RFX_DR=1.3940984 RFX_DV=1.3941026
.PARAM RFX_DTS=1.3940861 RFX_DTV=0.43451009 RFX_STATE=1

* the reflex's signal sources carry no current, and a current read through the kernel's
* sparse LU carries ~1e-11 of rounding: at the electronic ABSTOL of 1e-12 (A, here mL/s)
* Newton would chase that noise (hemorrhage.cir: 81 step rejections in 30 s, 41 % more
* iterations); 1e-9 mL/s is still far below any flow of the model
.OPTIONS ABSTOL=1e-9
