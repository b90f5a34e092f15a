* circulation.inc - the four-chamber circulation of netlists/circulation.cir as one body,
* for the scenario netlists (LVADs, haemorrhage, exercise, pathologies) to share.
*
* Include it, then override what the scenario changes with .PARAM lines AFTER the include
* (the last definition of a .PARAM wins, and the values that depend on it follow, as in
* ngspice):
*     .INCLUDE "lib/circulation.inc"
*     .PARAM K_ELV=0.3 VLV0=... (a failing LV and its own periodic initial state)
* The defaults below are circulation.cir's values and initial state, so with no override
* this body runs circulation.cir exactly (tests/cardio/test_scenarios.py holds the two
* equal). Every equation, parameter and source: docs/cardio-models.md, "The full
* circulation"; the scenario hooks: "Scenarios on the full circulation".
* With the reflex at its settled rest: lib/circulation_reflex.inc (this body, REFLEX=1
* and the closed loop's state), which circulation_reflex.cir and hemorrhage.cir include.
* Nodes the scenarios attach to: lv, sa (an LVAD from the LV to the aorta), the vessel
* nodes (a bleeding current source), th (the intrathoracic pressure, a pump's ref pin).
* Hooks (.PARAM, defaults = the normal adult):
*   K_ELV, K_ERV, K_EDP: scale Smith's LV and RV free-wall end-systolic elastances
*     E_LVF, E_RVF and the LV's EDPVR P0_LVF (systolic failure of either ventricle,
*     diastolic dysfunction);
*   AV_EOA > 0: a stenotic aortic valve (VALVE_ORIFICE, EOA in cm^2), else ideal;
*   MV_RLEAK > 0: a regurgitant mitral valve (VALVE_LEAKY), else ideal;
*   K_RS, K_CSA: scale the systemic peripheral resistances (with the reflex: the
*     resistances it sets) and the systemic arterial compliance C_SA (vasodilation,
*     hypertension, arterial stiffening);
*   REFLEX 1: the Ursino 1998 baroreflex (URSINO_REFLEX) sensing V(sa) and acting on the
*     peripheral resistances (R = K_RFX.theta), the venous unstressed volumes (through
*     the veins' reference nodes rsv, rev), the heart rate and both ventricles' Emax: the
*     chambers are then the phase-driven blocks (CARDIAC_PHASE paced by the reflex's V(hr),
*     SMITH_VENTRICLES_PH with its V(hp), V(emlv), V(emrv), ATRIUM_PH), so each beat lasts
*     what the reflex makes it and HR is not used. RFX_HEART 0 keeps the constant-rate
*     heart (HR, E_LVF/E_RVF) under the reflex: its vascular arm alone. RFX_STATE 1 starts
*     the reflex from the settled states RFX_Y ... RFX_DTV (URSINO_REFLEX's Y_I ... DTV_I)
*     instead of the rest state at the constant pressure P_RFX; PHI0 the cardiac phase;
*   the initial state VLV0 ... PPV0 (volumes mL, absolute pressures mmHg, flows mL/s;
*     with the reflex, PSV0 and PEV0 are the veins' pressures at the basal unstressed
*     volumes VU_SV, VU_EV, i.e. their stressed volume over C, so the blood volume does not
*     depend on REFLEX).
.INCLUDE "cardio.lib"

.PARAM HR=80 PTH=-4 EB=80 EC=0.375 AVD=0.12 TAW=0.09
.PARAM TA0={EC-SQRT(LN(20)/EB)-AVD}
* ventricles (Smith 2004 free walls; the septum and pericardium keep the block's defaults)
.PARAM E_LVF=2.8798 E_RVF=0.585 P0_LVF=0.1203 LAM_LVF=0.033 K_ELV=1 K_ERV=1 K_EDP=1
* atria (Shi 2006)
.PARAM EMIN_LA=0.15 EMAX_LA=0.25 V0_LA=4 EMIN_RA=0.15 EMAX_RA=0.25 V0_RA=4
* valves: open resistances (Smith 2004); pathologies off
.PARAM R_MV=0.0158 R_AV=0.018 R_TV=0.0237 R_PV=0.0055 AV_EOA=0 MV_RLEAK=0
* systemic vessels (Ursino 1998; C_SA Smith 2004; R_SP, R_EP x 0.75)
.PARAM C_SA=1.4466 R_SA=0.06 L_SA=2.2e-4 C_SP=2.05 C_EP=1.67 R_SP=2.48 R_EP=1.055
.PARAM C_SV=61.11 R_SV=0.038 C_EV=50 R_EV=0.016
* pulmonary vessels (Ursino 1998; C_PA Smith 2004; R_PP x 0.75), in the thorax
.PARAM C_PA=2.71 R_PA=0.023 L_PA=1.8e-4 C_PP=5.8 R_PP=0.06705 C_PV=25.37 R_PV_V=0.0056
* unstressed volumes (mL, Ursino 1998): blood that sets no pressure
.PARAM VU_SA=0 VU_SP=274.4 VU_EP=336.6 VU_SV=1121 VU_EV=1375 VU_PA=0 VU_PP=123 VU_PV=120
* reflex: off; K_RFX scales Ursino's resistances as R_SP, R_EP scale his basal values;
* P_RFX is the constant pressure the reflex's initial state is the steady state of
.PARAM REFLEX=0 K_RFX=0.75 P_RFX=92 RFX_HEART=1 PHI0=0
.PARAM RFX_STATE=0 RFX_Y=0 RFX_FES2=0 RFX_FES5=0 RFX_FEV=0 RFX_DE=0 RFX_DR=0 RFX_DV=0
.PARAM RFX_DTS=0 RFX_DTV=0
* scales of the systemic peripheral resistances and arterial compliance (1: as above)
.PARAM K_RS=1 K_CSA=1
* initial state: circulation.cir's (its periodic steady state)
.PARAM VLV0=111.61156 VRV0=102.83514 VLA0=56.41944 VRA0=52.40648
.PARAM PSA0=90.03955 QSA0=32.16754 PPER0=88.11317 PSV0=5.78114 PEV0=5.7261
.PARAM PPA0=13.07755 QPA0=34.48502 PPP0=12.28876 PPV0=5.25399
* the values used at the top level here (the subcircuits check their own parameters)
.RANGE HR > 0, AV_EOA MV_RLEAK >= 0, C_SP C_EP K_RS K_RFX > 0

V_TH th 0 {PTH}

.IF (REFLEX > 0)
* Ursino 1998's carotid baroreflex on the systemic arterial pressure (its arms: below)
.IF (RFX_STATE > 0)
X_RFX sa hp hr emlv emrv rsp rep vusv vuev fcs fes fev URSINO_REFLEX PARAMS: Y_I={RFX_Y}
+ FES_I={RFX_FES2} FES5_I={RFX_FES5} FEV_I={RFX_FEV} DE_I={RFX_DE} DR_I={RFX_DR}
+ DV_I={RFX_DV} DTS_I={RFX_DTS} DTV_I={RFX_DTV}
.ELSE
X_RFX sa hp hr emlv emrv rsp rep vusv vuev fcs fes fev URSINO_REFLEX PARAMS: P0={P_RFX}
.ENDIF
.ENDIF
* the heart: paced by the reflex (its rate, period and Emax) or at the constant HR
.IF (REFLEX > 0 && RFX_HEART > 0)
X_PH hr phi CARDIAC_PHASE PARAMS: PHI0={PHI0}
X_RA ra vra th phi hp ATRIUM_PH PARAMS: EMIN={EMIN_RA} EMAX={EMAX_RA} V0={V0_RA} TA0={TA0}
+ TAW={TAW} VA0={VRA0}
X_VEN lv rv vlv vrv vspt th phi hp emlv emrv SMITH_VENTRICLES_PH PARAMS: EB={EB} EC={EC}
+ ELVF={E_LVF*K_ELV} ERVF={E_RVF*K_ERV} P0LVF={P0_LVF*K_EDP} LLVF={LAM_LVF}
+ VLV0={VLV0} VRV0={VRV0}
X_LA la vla th phi hp ATRIUM_PH PARAMS: EMIN={EMIN_LA} EMAX={EMAX_LA} V0={V0_LA} TA0={TA0}
+ TAW={TAW} VA0={VLA0}
.ELSE
X_RA ra vra th ATRIUM PARAMS: EMIN={EMIN_RA} EMAX={EMAX_RA} V0={V0_RA} HR={HR} TA0={TA0}
+ TAW={TAW} VA0={VRA0}
X_VEN lv rv vlv vrv vspt th SMITH_VENTRICLES PARAMS: HR={HR} EB={EB} EC={EC}
+ ELVF={E_LVF*K_ELV} ERVF={E_RVF*K_ERV} P0LVF={P0_LVF*K_EDP} LLVF={LAM_LVF}
+ VLV0={VLV0} VRV0={VRV0}
X_LA la vla th ATRIUM PARAMS: EMIN={EMIN_LA} EMAX={EMAX_LA} V0={V0_LA} HR={HR} TA0={TA0}
+ TAW={TAW} VA0={VLA0}
.ENDIF

* right heart: tricuspid valve, pulmonary valve
V_TR ra t1 0
X_TV t1 rv VALVE_IDEAL PARAMS: R={R_TV}
V_PU rv p1 0
X_PV p1 pa VALVE_IDEAL PARAMS: R={R_PV}

* pulmonary circulation (compliances to th)
X_PA pa pp th VESSEL_CRL PARAMS: C={C_PA} R={R_PA} L={L_PA} P0={PPA0-PTH} Q0={QPA0}
X_PP pp pv th VESSEL_CR PARAMS: C={C_PP} R={R_PP} P0={PPP0-PTH}
X_PVN pv la th VESSEL_CR PARAMS: C={C_PV} R={R_PV_V} P0={PPV0-PTH}

* left heart: mitral valve, aortic valve
V_MI la m1 0
.IF (MV_RLEAK > 0)
X_MV m1 lv VALVE_LEAKY PARAMS: R={R_MV} RLEAK={MV_RLEAK}
.ELSE
X_MV m1 lv VALVE_IDEAL PARAMS: R={R_MV}
.ENDIF
V_AO lv a1 0
.IF (AV_EOA > 0)
X_AV a1 sa VALVE_ORIFICE PARAMS: R={R_AV} EOA={AV_EOA}
.ELSE
X_AV a1 sa VALVE_IDEAL PARAMS: R={R_AV}
.ENDIF

* systemic circulation: arteries, periphery (two beds in parallel), veins back to the RA
X_SA sa per 0 VESSEL_CRL PARAMS: C={C_SA*K_CSA} R={R_SA} L={L_SA} P0={PSA0} Q0={QSA0}
C_PER per 0 {C_SP+C_EP} IC={PPER0}
.IF (REFLEX > 0)
* the reflex's resistances and unstressed volumes replace the constants: a venous
* compliance's reference node sits at -(Vu(t) - VU)/C, so its pressure is (V - Vu(t))/C
* with V its total volume
* (RES_K's floor of 0.01 only keeps a Newton iterate that passes V(rsp) = 0 finite; the
* reflex's resistances stay above 1 mmHg.s/mL)
X_RSP per sv rsp RES_K PARAMS: K={K_RS*K_RFX} RMIN=0.01
X_REP per ev rep RES_K PARAMS: K={K_RS*K_RFX} RMIN=0.01
E_RSV rsv 0 VALUE={-(V(vusv)-VU_SV)/C_SV}
E_REV rev 0 VALUE={-(V(vuev)-VU_EV)/C_EV}
X_SV sv ra rsv VESSEL_CR PARAMS: C={C_SV} R={R_SV} P0={PSV0}
X_EV ev ra rev VESSEL_CR PARAMS: C={C_EV} R={R_EV} P0={PEV0}
.ELSE
R_SP per sv {R_SP*K_RS}
R_EP per ev {R_EP*K_RS}
X_SV sv ra 0 VESSEL_CR PARAMS: C={C_SV} R={R_SV} P0={PSV0}
X_EV ev ra 0 VESSEL_CR PARAMS: C={C_EV} R={R_EV} P0={PEV0}
.ENDIF
